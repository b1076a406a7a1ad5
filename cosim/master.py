"""The co-simulation master: opens the FMUs of a System, initializes them, runs an algorithm, records.

Example::

    result = simulate(system, JacobiConfig(step_size=1e-3),
                      Experiment(stop_time=1.0, output_interval=1e-2, observe=("mass.x",)))
    result.time, result["mass.x"], result.bonds["a"].residual, result.step_sizes

What happens after each step is the observers' (as libcosim's ``add_observer``): the recorders of the outputs
and the snapshots, the experiment's monitor and energy watch, progress, and any :class:`Observer` given to
:func:`simulate`; a new recorder or watch is an observer, and ``simulate`` does not change.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterator, Mapping, Optional, Union

import numpy as np

from .algorithms import (
    ALGORITHMS,
    Coupling,
    EnergyConfig,
    GaussSeidelConfig,
    InterfaceJacobianConfig,
    IterativeConfig,
    JacobiConfig,
    RejectedStep,
    StepLog,
    to_ns,
)
from .algorithms.coupling import NS_PER_S
from .fmu import FmuInstance
from .system import System, SystemDefinitionError, VariableRef

__all__ = ["AlgorithmConfig", "BondReport", "CosimResult", "DivergenceError", "EnergyWatch", "Experiment",
           "Monitor", "MonitorWatch", "Observer", "OutputRecorder", "Progress", "Run", "SnapshotRecorder", "algorithm_config",
           "simulate"]

AlgorithmConfig = Union[JacobiConfig, GaussSeidelConfig, EnergyConfig, IterativeConfig, InterfaceJacobianConfig]
ProgressCallback = Callable[[float, float], None]


class DivergenceError(RuntimeError):
    """A co-simulation left the range of valid results: the run's monitor or its energy watch stopped it.

    The message is one line: the algorithm, the time, the macro step and the cause.

    Attributes
    ----------
    algorithm : str — the algorithm's name; time : float — end of the accepted step that diverged [s];
    step_size : float — that macro step [s]; nominal_step : float — the algorithm's configured step_size [s];
    cause : str — what diverged; bond : str | None — the power bond, where the energy watch stopped the run;
    partial : CosimResult | None — what was recorded up to ``time``
    """

    def __init__(self, algorithm: str, time: float, step_size: float, nominal_step: float, cause: str,
                 bond: str | None = None, partial: "CosimResult | None" = None):
        step = f"macro step {_format_s(step_size)}" if step_size > 0 else "before the first step"
        if step_size > 0 and not math.isclose(step_size, nominal_step, rel_tol=1e-9):
            step += f" (step_size {_format_s(nominal_step)})"
        super().__init__(f"{algorithm} co-simulation diverged at t = {time:.6g} s, {step}: {cause}")
        self.algorithm, self.time, self.step_size, self.nominal_step = algorithm, time, step_size, nominal_step
        self.cause, self.bond, self.partial = cause, bond, partial

    def __reduce__(self):           # picklable (e.g. out of a worker process), without the partial result
        return type(self), (self.algorithm, self.time, self.step_size, self.nominal_step, self.cause, self.bond)


def _format_s(seconds: float) -> str:
    return f"{seconds * 1e3:.4g} ms" if abs(seconds) < 1.0 else f"{seconds:.4g} s"


@dataclass(frozen=True)
class Experiment:
    """What to simulate and record.

    stop_time : float — end time [s]
    start_time : float — start time [s]
    output_interval : float | None — record every interval [s] from the start (default: the algorithm's
        ``step_size``); the master steps onto every output time exactly
    output_times : tuple[float, ...] | None — explicit output times [s] instead of an interval
    observe : tuple[str, ...] | None — ``"instance.variable"`` to record (default: all Real outputs); Reals,
        Integers and Booleans (recorded as floats)
    record_steps : bool — also record at the end of every accepted macro step (the output times are still
        landed on exactly); without ``output_interval`` / ``output_times`` only the start and stop times are
        forced, so an adaptive algorithm is not held to its initial step by the default output grid
    snapshot_times : tuple[float, ...] — times [s] the master lands on exactly and reads ``snapshot_observe``
    snapshot_observe : tuple[str, ...] — variables read only at ``snapshot_times`` (e.g. large arrays)
    monitor : callable(time [s], values, bonds) -> str | None, or None — called at the start time and after
        every accepted macro step with the values of ``observe`` then (``"instance.variable"`` -> float) and
        the bonds' energy accounts so far (name -> BondReport); a string it returns is the cause of a
        divergence: the run stops with DivergenceError. The master stays physics-free: what is impossible is
        the caller's to say
    max_created_energy : float | None — energy watch: stop with DivergenceError when the energy a power bond's
        coupling has created so far (``BondReport.created``) exceeds ``created_energy_floor`` plus this fraction
        of the energy it carried (``BondReport.throughput``) [-]; None: off
    created_energy_floor : float — the energy watch's absolute allowance [J]
    """

    stop_time: float
    start_time: float = 0.0
    output_interval: float | None = None
    output_times: tuple[float, ...] | None = None
    observe: tuple[str, ...] | None = None
    record_steps: bool = False
    snapshot_times: tuple[float, ...] = ()
    snapshot_observe: tuple[str, ...] = ()
    monitor: Optional["Monitor"] = None
    max_created_energy: float | None = None
    created_energy_floor: float = 0.0

    def __post_init__(self):
        if not self.stop_time > self.start_time:
            raise ValueError(f"stop_time must be > start_time = {self.start_time} s, got {self.stop_time}")
        if self.output_interval is not None and not self.output_interval > 0:
            raise ValueError(f"output_interval must be > 0 s, got {self.output_interval}")
        if self.output_interval is not None and self.output_times is not None:
            raise ValueError("give output_interval or output_times, not both")
        if self.output_times is not None:
            times = tuple(float(t) for t in self.output_times)
            if any(not self.start_time <= t <= self.stop_time for t in times):
                raise ValueError(f"output_times must lie in [start_time, stop_time] = "
                                 f"[{self.start_time}, {self.stop_time}] s")
            object.__setattr__(self, "output_times", times)
        if self.observe is not None:
            object.__setattr__(self, "observe", tuple(self.observe))
        snaps = tuple(float(t) for t in self.snapshot_times)
        if any(not self.start_time <= t <= self.stop_time for t in snaps):
            raise ValueError(f"snapshot_times must lie in [start_time, stop_time] = "
                             f"[{self.start_time}, {self.stop_time}] s")
        object.__setattr__(self, "snapshot_times", snaps)
        object.__setattr__(self, "snapshot_observe", tuple(self.snapshot_observe))
        if self.monitor is not None and not callable(self.monitor):
            raise ValueError(f"monitor must be callable(time, values, bonds) or None, got {self.monitor!r}")
        if self.max_created_energy is not None and not (math.isfinite(self.max_created_energy)
                                                        and self.max_created_energy >= 0):
            raise ValueError(f"max_created_energy must be >= 0 (a fraction of the energy a bond carried) or None, "
                             f"got {self.max_created_energy!r}")
        if not (math.isfinite(self.created_energy_floor) and self.created_energy_floor >= 0):
            raise ValueError(f"created_energy_floor must be >= 0 J, got {self.created_energy_floor!r}")

    def output_ns(self, default_interval: float) -> np.ndarray:
        """Sorted unique output times [ns] (with the start time when an interval is used)."""
        start, stop = to_ns(self.start_time), to_ns(self.stop_time)
        if self.record_steps and self.output_times is None and self.output_interval is None:
            return np.array([start, stop], dtype=np.int64)
        if self.output_times is not None:
            return np.unique([to_ns(t) for t in self.output_times]).astype(np.int64)
        step = to_ns(self.output_interval or default_interval)
        times = list(range(start, stop, step)) + [stop]
        return np.array(times, dtype=np.int64)


@dataclass(frozen=True)
class BondReport:
    """Energy account of one power bond over the run (definitions: :class:`cosim.algorithms.StepLog`).

    energy : float — energy delivered from the effort side to the flow side, mean of both sides' account [J]
    energy_effort_side, energy_flow_side : float — each side's account: held input times the trapezoidal
        mean of its own output over each step [J]
    residual : float — accumulated ECCO energy residual, sum over steps of h |P_effort - P_flow| with
        P = output at the step end times the held input [J]
    throughput : float — the energy the bond carried, whatever its direction: sum over steps of the larger of
        the two sides' accounts of the step, in magnitude [J]
    created : float — energy the coupling created on the bond, ``energy_flow_side - energy_effort_side`` [J]
    """

    name: str
    energy: float
    energy_effort_side: float
    energy_flow_side: float
    residual: float
    throughput: float = 0.0

    @property
    def created(self) -> float:
        return self.energy_flow_side - self.energy_effort_side


#: ``Experiment.monitor``: (time [s], observed values, bond accounts) -> cause of a divergence, or None
Monitor = Callable[[float, Mapping[str, float], Mapping[str, BondReport]], Optional[str]]


@dataclass
class CosimResult:
    """Outcome of :func:`simulate`.

    time : ndarray — output times [s] (with ``record_steps``: also every accepted step end);
    values : dict ``"instance.variable"`` -> ndarray over ``time``;
    bonds : dict name -> BondReport; step_times, step_sizes : ndarray — start [s] and length [s] of each
    accepted macro step; iterations : ndarray[int] — coupling iterations per accepted step (1 if not
    iterative); rejected : list[RejectedStep]; unconverged : int — iterative steps accepted unconverged;
    snapshot_time : ndarray — the snapshot times [s]; snapshots : dict ``"instance.variable"`` -> ndarray
    over ``snapshot_time``
    """

    algorithm: str
    time: np.ndarray
    values: dict[str, np.ndarray]
    bonds: dict[str, BondReport]
    step_times: np.ndarray
    step_sizes: np.ndarray
    iterations: np.ndarray
    rejected: list[RejectedStep] = field(default_factory=list)
    unconverged: int = 0
    snapshot_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    snapshots: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[name]


def algorithm_config(name: str, **parameters) -> AlgorithmConfig:
    """Config of algorithm ``name`` (``jacobi``, ``gauss-seidel``, ``energy``, ``iterative``,
    ``interface-jacobian``)."""
    try:
        config_type = ALGORITHMS[name][0]
    except KeyError:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {name!r}") from None
    return config_type(**parameters)


class _Recorder:
    """Reads the observed variables (one call per instance and FMI type, into precomputed buffers) and
    appends one row per :meth:`record`; Integers and Booleans are recorded as floats. With ``along``, the
    Reals are read along with the coupled outputs (``FmuInstance.read_along``): for what is read every step."""

    def __init__(self, system: System, instances: dict[str, FmuInstance], observe: tuple[str, ...],
                 along: bool = False):
        self.names = list(dict.fromkeys(observe))
        columns: dict[tuple[str, str], list[int]] = {}
        for k, name in enumerate(self.names):
            ref = VariableRef.parse(name)
            if ref.instance not in instances:
                raise SystemDefinitionError(f"observed variable {name}: unknown component '{ref.instance}'")
            kind = system.variable(ref).type
            if kind not in ("Real", "Integer", "Boolean", "Enumeration"):
                raise SystemDefinitionError(f"observed variable {name} is a {kind}; Real, Integer and Boolean "
                                            f"variables can be recorded")
            columns.setdefault((ref.instance, kind), []).append(k)
        self.groups = [(instances[inst], instances[inst].refs([VariableRef.parse(self.names[k]).variable
                                                                for k in cols], kind), _index(cols))
                       for (inst, kind), cols in columns.items()]
        for inst, refs, _ in self.groups if along else ():
            if refs.type == "Real":
                inst.read_along(refs)
        self.rows: list[np.ndarray] = []

    def read(self) -> np.ndarray:
        row = np.empty(len(self.names))
        for inst, refs, cols in self.groups:
            row[cols] = inst.get(refs)
        return row

    def record(self) -> None:
        self.rows.append(self.read())

    def columns(self) -> dict[str, np.ndarray]:
        data = np.array(self.rows, dtype=float).reshape(len(self.rows), len(self.names))
        return {name: data[:, k] for k, name in enumerate(self.names)}


def _index(columns: list[int]) -> Union[slice, np.ndarray]:
    """``columns`` as a slice where they are consecutive (quicker to assign to), else an index array."""
    if columns == list(range(columns[0], columns[-1] + 1)):
        return slice(columns[0], columns[-1] + 1)
    return np.array(columns, dtype=np.intp)


def _all_real_outputs(system: System) -> tuple[str, ...]:
    return tuple(f"{n}.{v.name}" for n in system.components for v in system.model_description(n).modelVariables
                 if v.causality == "output" and v.type == "Real")


class Run:
    """What an :class:`Observer` sees of a running co-simulation: the ``system``, the ``algorithm``'s config,
    the ``experiment``, the open ``instances`` (name -> FmuInstance), the ``coupling`` and its step ``log``, the
    current time ``time_ns`` and the stop time ``stop_ns`` [ns]; :meth:`partial` is the result recorded so far."""

    def __init__(self, system: System, algorithm: AlgorithmConfig, experiment: Experiment,
                 instances: dict[str, FmuInstance], coupling: Coupling, log: StepLog, start_ns: int, stop_ns: int):
        self.system, self.algorithm, self.experiment = system, algorithm, experiment
        self.instances, self.coupling, self.log = instances, coupling, log
        self.time_ns, self.stop_ns = start_ns, stop_ns
        self.recorder: Optional["OutputRecorder"] = None
        self.snapshots: Optional["SnapshotRecorder"] = None

    @property
    def time(self) -> float:
        """The current time [s]."""
        return self.time_ns / NS_PER_S

    def bonds(self) -> Mapping[str, BondReport]:
        """The power bonds' energy accounts so far (name -> BondReport)."""
        return _BondAccounts(self.coupling, self.log)

    def partial(self) -> CosimResult:
        """The result recorded up to now (for a DivergenceError)."""
        return _result(self.algorithm, self.recorder, self.coupling, self.log, self.snapshots)

    def diverged(self, cause: str, h_ns: int, bond: str | None = None) -> DivergenceError:
        """The DivergenceError of a cause found after the step of ``h_ns`` [ns] that ended now."""
        return DivergenceError(self.algorithm.name, self.time, h_ns / NS_PER_S, self.algorithm.step_size, cause,
                               bond, self.partial())


class Observer:
    """Watches a co-simulation, as libcosim's observers do: :func:`simulate` calls :meth:`started` once the
    FMUs are initialised, :meth:`stepped` at the start time (``h_ns`` 0) and after every accepted macro step
    of ``h_ns`` [ns] (``run.time_ns`` is its end), in the order the observers are given, and :meth:`finished`
    after the last step. An observer stops the run by raising (``raise run.diverged(cause, h_ns)``)."""

    def started(self, run: Run) -> None:
        """The FMUs are initialised; nothing has been recorded."""

    def stepped(self, run: Run, h_ns: int) -> None:
        """The co-simulation stands at ``run.time_ns`` after a step of ``h_ns`` [ns] (0: the start)."""

    def finished(self, run: Run) -> None:
        """The run reached its stop time."""


class OutputRecorder(Observer):
    """Records ``experiment.observe`` (default: every Real output) at the output times, and with
    ``record_steps`` at every accepted step end; ``last`` is the latest row, read now where it was not stored."""

    def __init__(self, observe: tuple[str, ...] | None, output_ns: np.ndarray, record_steps: bool):
        self.observe, self.outputs, self.record_steps = observe, set(output_ns.tolist()), record_steps
        self.times: list[int] = []
        self.recorder: Optional[_Recorder] = None
        self.stored = False

    def started(self, run: Run) -> None:
        observe = self.observe if self.observe is not None else _all_real_outputs(run.system)
        self.recorder = _Recorder(run.system, run.instances, observe, along=True)

    def stepped(self, run: Run, h_ns: int) -> None:
        self.stored = run.time_ns in self.outputs or self.record_steps
        if self.stored:
            self.recorder.record()
            self.times.append(run.time_ns)

    def last(self) -> dict[str, float]:
        """The observed values now (``"instance.variable"`` -> value)."""
        row = self.recorder.rows[-1] if self.stored else self.recorder.read()
        return dict(zip(self.recorder.names, row.tolist()))


class SnapshotRecorder(Observer):
    """Reads ``experiment.snapshot_observe`` at the snapshot times."""

    def __init__(self, observe: tuple[str, ...], snapshot_ns: np.ndarray):
        self.observe, self.snapshot_ns, self.when = observe, snapshot_ns, set(snapshot_ns.tolist())
        self.recorder: Optional[_Recorder] = None

    def started(self, run: Run) -> None:
        self.recorder = _Recorder(run.system, run.instances, self.observe)

    def stepped(self, run: Run, h_ns: int) -> None:
        if run.time_ns in self.when:
            self.recorder.record()


class MonitorWatch(Observer):
    """``experiment.monitor``: its cause, if it gives one, stops the run (at the start too)."""

    def __init__(self, monitor: Monitor, outputs: OutputRecorder):
        self.monitor, self.outputs = monitor, outputs

    def stepped(self, run: Run, h_ns: int) -> None:
        cause = self.monitor(run.time, self.outputs.last(), run.bonds())
        if cause is not None:
            raise run.diverged(str(cause), h_ns)


class EnergyWatch(Observer):
    """Stops the run when the energy a power bond's coupling created passes ``floor`` [J] plus ``fraction`` of
    the energy the bond carried (``Experiment.max_created_energy``, ``created_energy_floor``)."""

    def __init__(self, fraction: float, floor: float):
        self.fraction, self.floor = fraction, floor

    def stepped(self, run: Run, h_ns: int) -> None:
        if h_ns <= 0:
            return
        log = run.log
        created, allowed = log.created, self.floor + self.fraction * log.throughput
        within = created <= allowed                         # NaN counts as over
        if within.all():
            return
        over = np.flatnonzero(~within)
        k = int(over[np.argmax((created - allowed)[over])]) if np.all(np.isfinite(created[over])) else int(over[0])
        bond = run.coupling.bond_names[k]
        raise run.diverged(f"power bond '{bond}' created {created[k]:.4g} J, beyond {self.floor:g} J + "
                           f"{self.fraction:g} x the {log.throughput[k]:.4g} J it carried", h_ns, bond)


class Progress(Observer):
    """Calls ``callback(time [s], stop_time [s])`` after every accepted macro step."""

    def __init__(self, callback: ProgressCallback):
        self.callback = callback

    def stepped(self, run: Run, h_ns: int) -> None:
        if h_ns > 0:
            self.callback(run.time, run.stop_ns / NS_PER_S)


def simulate(system: System, algorithm: AlgorithmConfig, experiment: Experiment,
             progress: ProgressCallback | None = None, observers: tuple[Observer, ...] = ()) -> CosimResult:
    """Co-simulate ``system`` with ``algorithm`` over ``experiment``.

    Parameters
    ----------
    system : System — validated here (SystemDefinitionError, CausalityError, UnitMismatchError)
    algorithm : JacobiConfig | GaussSeidelConfig | EnergyConfig | IterativeConfig
    experiment : Experiment — what is recorded, and its ``monitor`` and energy watch (``max_created_energy``),
        checked after every accepted macro step
    progress : callable(time [s], stop_time [s]) | None — called after every accepted macro step
    observers : Observer, ... — more observers, called after the experiment's own (the recorders, the
        monitor, the energy watch) and before ``progress``

    Returns
    -------
    CosimResult

    Raises
    ------
    FmuCallError — an FMI call failed (names the instance, the call and the time)
    DivergenceError — the monitor returned a cause, or a bond's created energy passed the energy watch (or an
        observer raised one); it carries what was recorded up to then (``partial``)
    """
    entry = ALGORITHMS.get(getattr(algorithm, "name", None))
    if entry is None or not isinstance(algorithm, entry[0]):
        raise TypeError(f"algorithm must be one of the configs {[c.__name__ for c, _ in ALGORITHMS.values()]}, "
                        f"got {type(algorithm).__name__}")
    if not all(isinstance(o, Observer) for o in observers):
        raise TypeError(f"observers must be cosim.Observer instances, got {[type(o).__name__ for o in observers]}")
    system.validate()
    out_ns = experiment.output_ns(algorithm.step_size)
    snap_ns = np.unique([to_ns(t) for t in experiment.snapshot_times]).astype(np.int64)
    start_ns, stop_ns = to_ns(experiment.start_time), to_ns(experiment.stop_time)
    targets = np.union1d(out_ns, snap_ns)          # the times the master lands on exactly
    recorder = OutputRecorder(experiment.observe, out_ns, experiment.record_steps)
    snapper = SnapshotRecorder(experiment.snapshot_observe, snap_ns)
    watching: list[Observer] = [recorder, snapper]
    if experiment.monitor is not None:
        watching.append(MonitorWatch(experiment.monitor, recorder))
    if experiment.max_created_energy is not None:
        watching.append(EnergyWatch(experiment.max_created_energy, experiment.created_energy_floor))
    watching += [*observers, *([Progress(progress)] if progress is not None else [])]
    instances: dict[str, FmuInstance] = {}
    algo = None
    try:
        for name, component in system.components.items():
            instances[name] = FmuInstance(component.fmu, name, system.model_description(name))
            if component.parameters:
                instances[name].set_values(dict(component.parameters))
        coupling = Coupling(system, instances)
        log = StepLog(coupling)
        run = Run(system, algorithm, experiment, instances, coupling, log, start_ns, stop_ns)
        run.recorder, run.snapshots = recorder, snapper
        for observer in watching:
            observer.started(run)
        algo = entry[1](algorithm, coupling, log)
        coupling.initialize(start_ns, stop_ns)
        algo.start(start_ns)
        for observer in watching:
            observer.stepped(run, 0)
        t = start_ns
        j = int(np.searchsorted(targets, t, side="right"))
        while t < stop_ns:
            target = int(targets[j]) if j < len(targets) else stop_ns
            h = algo.step(t, target - t)
            if h <= 0:  # pragma: no cover - guards against a faulty algorithm
                raise RuntimeError(f"algorithm '{algorithm.name}' made no progress at t = {t / NS_PER_S} s")
            t += h
            if t == target:
                j += 1
            run.time_ns = t
            for observer in watching:
                observer.stepped(run, h)
        for observer in watching:
            observer.finished(run)
        for inst in instances.values():
            inst.terminate()
    finally:
        if algo is not None:
            algo.close()
        for inst in instances.values():
            inst.close()
    return run.partial()


def _bond_reports(coupling: Coupling, log: StepLog) -> dict[str, BondReport]:
    return dict(_BondAccounts(coupling, log).items())


class _BondAccounts(Mapping):
    """The bonds' accounts so far as a mapping name -> BondReport, each made when it is looked up (the
    monitor runs every step and mostly looks up one bond, or none)."""

    def __init__(self, coupling: Coupling, log: StepLog):
        self._names = coupling.bond_names
        self._columns = (log.energy_effort.tolist(), log.energy_flow.tolist(), log.residual.tolist(),
                         log.throughput.tolist())

    def __getitem__(self, name: str) -> BondReport:
        try:
            k = self._names.index(name)
        except ValueError:
            raise KeyError(name) from None
        e, f, r, p = (column[k] for column in self._columns)
        return BondReport(name, 0.5 * (e + f), e, f, r, p)

    def __contains__(self, name: object) -> bool:
        return name in self._names

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


def _result(algorithm: AlgorithmConfig, outputs: OutputRecorder, coupling: Coupling, log: StepLog,
            snapshots: SnapshotRecorder) -> CosimResult:
    recorded = snapshots.recorder.rows if snapshots.recorder is not None else []
    n_snaps = len(recorded)
    return CosimResult(
        algorithm=algorithm.name,
        time=np.array(outputs.times, dtype=np.int64) / NS_PER_S,
        values=outputs.recorder.columns(),
        bonds=_bond_reports(coupling, log),
        step_times=np.array(log.times, dtype=np.int64) / NS_PER_S,
        step_sizes=np.array(log.sizes, dtype=np.int64) / NS_PER_S,
        iterations=np.array(log.iterations, dtype=int),
        rejected=list(log.rejected),
        unconverged=log.unconverged,
        snapshot_time=snapshots.snapshot_ns[:n_snaps] / NS_PER_S,
        snapshots=snapshots.recorder.columns(),
    )
