"""The co-simulation master: opens the FMUs of a System, initializes them, runs an algorithm, records.

Example::

    result = simulate(system, JacobiConfig(step_size=1e-3),
                      Experiment(stop_time=1.0, output_interval=1e-2, observe=("mass.x",)))
    result.time, result["mass.x"], result.bonds["a"].residual, result.step_sizes
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Union

import numpy as np

from .algorithms import (
    ALGORITHMS,
    Coupling,
    EnergyConfig,
    GaussSeidelConfig,
    IterativeConfig,
    JacobiConfig,
    RejectedStep,
    StepLog,
    to_ns,
)
from .algorithms.coupling import NS_PER_S
from .fmu import FmuInstance
from .system import System, SystemDefinitionError, VariableRef

__all__ = ["AlgorithmConfig", "BondReport", "CosimResult", "Experiment", "algorithm_config", "simulate"]

AlgorithmConfig = Union[JacobiConfig, GaussSeidelConfig, EnergyConfig, IterativeConfig]
ProgressCallback = Callable[[float, float], None]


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
    """

    stop_time: float
    start_time: float = 0.0
    output_interval: float | None = None
    output_times: tuple[float, ...] | None = None
    observe: tuple[str, ...] | None = None
    record_steps: bool = False
    snapshot_times: tuple[float, ...] = ()
    snapshot_observe: tuple[str, ...] = ()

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
    """

    name: str
    energy: float
    energy_effort_side: float
    energy_flow_side: float
    residual: float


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
    """Config of algorithm ``name`` (``jacobi``, ``gauss-seidel``, ``energy``, ``iterative``)."""
    try:
        config_type = ALGORITHMS[name][0]
    except KeyError:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {name!r}") from None
    return config_type(**parameters)


class _Recorder:
    """Reads the observed variables of each instance (Reals by one fast call per instance, Integers and
    Booleans through the slow path) and appends one row per :meth:`record`."""

    def __init__(self, system: System, instances: dict[str, FmuInstance], observe: tuple[str, ...]):
        self.names = list(dict.fromkeys(observe))
        reals: dict[str, list[int]] = {}
        self.others: list[tuple[FmuInstance, str, int]] = []
        for k, name in enumerate(self.names):
            ref = VariableRef.parse(name)
            if ref.instance not in instances:
                raise SystemDefinitionError(f"observed variable {name}: unknown component '{ref.instance}'")
            kind = system.variable(ref).type
            if kind == "Real":
                reals.setdefault(ref.instance, []).append(k)
            elif kind in ("Integer", "Boolean", "Enumeration"):
                self.others.append((instances[ref.instance], ref.variable, k))
            else:
                raise SystemDefinitionError(f"observed variable {name} is a {kind}; Real, Integer and Boolean "
                                            f"variables can be recorded")
        self.groups = [(instances[inst], instances[inst].real_refs([VariableRef.parse(self.names[k]).variable
                                                                    for k in cols]), cols)
                       for inst, cols in reals.items()]
        self.rows: list[np.ndarray] = []

    def record(self) -> None:
        row = np.empty(len(self.names))
        for inst, refs, cols in self.groups:
            row[cols] = inst.get_real(refs)
        for inst, variable, k in self.others:
            row[k] = float(inst.get_values([variable])[variable])
        self.rows.append(row)

    def columns(self) -> dict[str, np.ndarray]:
        data = np.array(self.rows, dtype=float).reshape(len(self.rows), len(self.names))
        return {name: data[:, k] for k, name in enumerate(self.names)}


def _all_real_outputs(system: System) -> tuple[str, ...]:
    return tuple(f"{n}.{v.name}" for n in system.components for v in system.model_description(n).modelVariables
                 if v.causality == "output" and v.type == "Real")


def simulate(system: System, algorithm: AlgorithmConfig, experiment: Experiment,
             progress: ProgressCallback | None = None) -> CosimResult:
    """Co-simulate ``system`` with ``algorithm`` over ``experiment``.

    Parameters
    ----------
    system : System — validated here (SystemDefinitionError, CausalityError, UnitMismatchError)
    algorithm : JacobiConfig | GaussSeidelConfig | EnergyConfig | IterativeConfig
    experiment : Experiment
    progress : callable(time [s], stop_time [s]) | None — called after every accepted macro step

    Returns
    -------
    CosimResult

    Raises
    ------
    FmuCallError — an FMI call failed (names the instance, the call and the time)
    """
    entry = ALGORITHMS.get(getattr(algorithm, "name", None))
    if entry is None or not isinstance(algorithm, entry[0]):
        raise TypeError(f"algorithm must be one of the configs {[c.__name__ for c, _ in ALGORITHMS.values()]}, "
                        f"got {type(algorithm).__name__}")
    system.validate()
    out_ns = experiment.output_ns(algorithm.step_size)
    snap_ns = np.unique([to_ns(t) for t in experiment.snapshot_times]).astype(np.int64)
    start_ns, stop_ns = to_ns(experiment.start_time), to_ns(experiment.stop_time)
    targets = np.union1d(out_ns, snap_ns)          # the times the master lands on exactly
    outputs, snapshot_set = set(out_ns.tolist()), set(snap_ns.tolist())
    instances: dict[str, FmuInstance] = {}
    algo = None
    try:
        for name, component in system.components.items():
            instances[name] = FmuInstance(component.fmu, name, system.model_description(name))
            if component.parameters:
                instances[name].set_values(dict(component.parameters))
        coupling = Coupling(system, instances)
        observe = experiment.observe if experiment.observe is not None else _all_real_outputs(system)
        recorder = _Recorder(system, instances, observe)
        snapper = _Recorder(system, instances, experiment.snapshot_observe)
        recorded: list[int] = []
        log = StepLog(coupling)
        algo = entry[1](algorithm, coupling, log)
        coupling.initialize(start_ns, stop_ns)
        algo.start(start_ns)

        t = start_ns

        def record(now: int, step_end: bool) -> None:
            if now in outputs or (step_end and experiment.record_steps):
                recorder.record()
                recorded.append(now)
            if now in snapshot_set:
                snapper.record()

        record(t, experiment.record_steps)
        j = int(np.searchsorted(targets, t, side="right"))
        while t < stop_ns:
            target = int(targets[j]) if j < len(targets) else stop_ns
            h = algo.step(t, target - t)
            if h <= 0:  # pragma: no cover - guards against a faulty algorithm
                raise RuntimeError(f"algorithm '{algorithm.name}' made no progress at t = {t / NS_PER_S} s")
            t += h
            if t == target:
                j += 1
            record(t, True)
            if progress is not None:
                progress(t / NS_PER_S, stop_ns / NS_PER_S)
        for inst in instances.values():
            inst.terminate()
    finally:
        if algo is not None:
            algo.close()
        for inst in instances.values():
            inst.close()

    bonds = {name: BondReport(name, float(0.5 * (e + f)), float(e), float(f), float(r))
             for name, e, f, r in zip(coupling.bond_names, log.energy_effort, log.energy_flow, log.residual)}
    return CosimResult(
        algorithm=algorithm.name,
        time=np.array(recorded, dtype=np.int64) / NS_PER_S,
        values=recorder.columns(),
        bonds=bonds,
        step_times=np.array(log.times, dtype=np.int64) / NS_PER_S,
        step_sizes=np.array(log.sizes, dtype=np.int64) / NS_PER_S,
        iterations=np.array(log.iterations, dtype=int),
        rejected=list(log.rejected),
        unconverged=log.unconverged,
        snapshot_time=snap_ns / NS_PER_S,
        snapshots=snapper.columns(),
    )
