"""Case 2 as a co-simulation of the three FMUs: the master of ``cosim`` or libcosim (libcosimpy).

``run_cosim`` reads ``SoftContactRolling.ssp``, overrides every FMU parameter from the :class:`RollConfig`
(:func:`roll_parameters`: layer and interface, disc, trajectory and gains, and the consistent initial
equilibrium), co-simulates it and maps the FMU outputs onto the columns of the monolithic reference, so
that :func:`cosim.compare.compare` can put the two side by side. ``run_libcosim`` runs the same FMUs in
libcosim: fixed step from a copy of the written ``OspSystemStructure.xml``, or ECCO with the system read
from it.

Example::

    result = run_cosim(RollConfig(), "jacobi", step=1e-3)
    result.series["x"], result.snapshots[0].Fn, result.extra["bonds"]
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
import weakref
from dataclasses import fields
from functools import lru_cache
from pathlib import Path
from typing import Callable, Optional
from xml.etree import ElementTree as ET

import numpy as np

from .algorithms import EnergyConfig, GaussSeidelConfig, IterativeConfig, JacobiConfig
from .master import AlgorithmConfig, CosimResult, Experiment, simulate
from .osp import read_osp
from .reference import SERIES_COLUMNS
from .roll import RollResult, Snapshot, sinkage
from .scenarios import RollConfig
from .ssp import read_ssp
from .system import System

__all__ = ["ALGORITHM_NAMES", "DEFAULT_ALGORITHM", "DEFAULT_ENERGY_TOLERANCE", "DEFAULT_STEP", "ENERGY_MAX_STEPS",
           "SERIES_VARIABLES", "algorithm_for", "energy_tolerance", "ensure_fmus", "roll_parameters", "run_cosim",
           "run_libcosim", "softroll_system", "write_osp_variant"]

Progress = Optional[Callable[[float, float], None]]
ALGORITHM_NAMES = ("jacobi", "gauss-seidel", "energy", "iterative")
#: default macro step [s] per algorithm (nominal step for energy): the largest that meets the accuracy targets
#: on Case 2 (README). Jacobi needs 0.5 ms for the contact forces of Fig. 7 within 5 % of the reference (its
#: error is the PD controller's one-step lag, see run_cosim)
DEFAULT_STEP = {"jacobi": 5e-4, "gauss-seidel": 1.25e-3, "energy": 1e-3, "iterative": 1.25e-3}
DEFAULT_ALGORITHM = "gauss-seidel"
SWEEP_ORDER = ("layer", "disc", "controller")   # Gauss-Seidel order: contact force, then the disc, then the PD
DEFAULT_ENERGY_TOLERANCE = 1e-5     # abs [J] and rel energy-residual tolerance at energy's default step
#: the energy algorithm's largest macro step, in nominal steps. The energy residual is blind where the bonds
#: carry little power (the start of the move, the rest), yet x still drifts there at the rate of the step.
#: Observed order in x on Case 2 (`softroll convergence`): 1.00 with 2, 0.89 with 4, 0.93 with 8 (README)
ENERGY_MAX_STEPS = 2
SSP_FILE, OSP_FILE = "SoftContactRolling.ssp", "OspSystemStructure.xml"
OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"

#: reference column -> FMU variable ("t" is the communication time, "sinkage" is derived from "y")
SERIES_VARIABLES = {
    "x": "disc.contact.x", "y": "disc.contact.y", "theta": "disc.contact.theta",
    "vx": "disc.contact.v_x", "vy": "disc.contact.v_y", "omega": "disc.contact.omega",
    "p_x": "disc.p_x", "p_y": "disc.p_y", "L_z": "disc.L_z",
    "F_c": "controller.actuator.F", "x_d": "controller.x_d",
    "contact_nodes": "layer.contact_node_count", "contact_width": "layer.contact_width",
    "max_deformation": "layer.max_deformation",
    "F_x": "layer.contact.F_x", "F_y": "layer.contact.F_y", "tau": "layer.contact.tau",
}
ENERGY_VARIABLES = ("disc.kinetic_energy", "layer.elastic_energy", "layer.dissipated_energy")
POSE_VARIABLES = ("disc.contact.x", "disc.contact.y", "disc.contact.theta")


# ---------------------------------------------------------------------------- the system
def ensure_fmus(fmu_dir: Path | None = None) -> Path:
    """The FMU folder (default ``dist/fmu``), rebuilt first where ``build_fmu.is_stale`` says so."""
    import build_fmu

    fmu_dir = Path(fmu_dir) if fmu_dir is not None else build_fmu.DEFAULT_OUT
    if build_fmu.is_stale(fmu_dir):
        build_fmu.build_all(fmu_dir, log=None)
    return fmu_dir


@lru_cache(maxsize=8)
def _equilibrium_pose(config: RollConfig) -> tuple[float, float, float]:
    from softlayer import LayerModel, solve_static

    solution = solve_static(LayerModel(config.layer), config.contact, config.disc.radius, config.x0,
                            config.disc.weight)
    return tuple(float(v) for v in solution.pose)


def _plain(value):
    """Python scalar for an FMI setter (bool stays bool, int stays int)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    return float(value)


def roll_parameters(config: RollConfig) -> dict[str, dict[str, object]]:
    """Every FMU parameter of Case 2 per instance (``layer``, ``disc``, ``controller``).

    The layer starts in the static equilibrium of the disc at x0 under m g (``initial.*``) and the disc at
    the pose of that equilibrium (``softlayer.statics.solve_static``), at rest: with ``travel = 0`` nothing
    moves.
    """
    x, y, theta = _equilibrium_pose(config)
    layer = {f"layer.{f.name}": _plain(getattr(config.layer, f.name)) for f in fields(config.layer)}
    layer.update({f"interface.{f.name}": _plain(getattr(config.contact, f.name)) for f in fields(config.contact)})
    layer.update({"disc_radius": config.disc.radius, "initial.equilibrium": True, "initial.x": config.x0,
                  "initial.weight": config.disc.weight,
                  "solver.max_step": config.step})      # the layer integrates as the reference does
    disc = {"mass": config.disc.mass, "radius": config.disc.radius, "gravity": config.disc.gravity,
            "x0": x, "y0": y, "theta0": theta, "v_x0": 0.0, "v_y0": 0.0, "omega0": 0.0}
    controller = {"trajectory.start": config.x0, "trajectory.travel": config.travel,
                  "trajectory.duration": config.duration, "trajectory.t_start": config.t_start,
                  "kp": config.kp, "kd": config.kd}
    return {"layer": layer, "disc": {k: float(v) for k, v in disc.items()},
            "controller": {k: float(v) for k, v in controller.items()}}


def softroll_system(fmu_dir: Path, config: RollConfig) -> System:
    """The system of ``fmu_dir/SoftContactRolling.ssp`` with every parameter taken from ``config``.

    The SSP is unpacked into a temporary folder that is removed when the System is garbage-collected.
    """
    ssp = Path(fmu_dir) / SSP_FILE
    if not ssp.is_file():
        raise FileNotFoundError(f"{ssp} does not exist; build it with 'python build_fmu.py --out {fmu_dir}'")
    folder = tempfile.mkdtemp(prefix="softroll_ssp_")
    system = read_ssp(ssp, folder)
    weakref.finalize(system, shutil.rmtree, folder, True)
    for instance, values in roll_parameters(config).items():
        for name, value in values.items():
            system.set_parameter(instance, name, value)
    return system


def _n_top(system: System) -> int:
    return sum(v.name.startswith("surface.uy[") for v in system.model_description("layer").modelVariables)


def _surface_variables(n_top: int) -> tuple[str, ...]:
    return tuple(f"layer.surface.{q}[{i}]" for q in ("uy", "Fn", "Ft") for i in range(1, n_top + 1))


def energy_tolerance(step: float) -> float:
    """Default energy-residual tolerance (abs [J] and rel) of the energy algorithm at nominal step ``step`` [s]:
    DEFAULT_ENERGY_TOLERANCE at DEFAULT_STEP["energy"], scaled by step^2. A step's residual grows as h^2, so
    the steps the controller picks then scale with ``step``, and halving ``step`` halves them all."""
    return DEFAULT_ENERGY_TOLERANCE * (step / DEFAULT_STEP["energy"]) ** 2


def algorithm_for(name: str, step: float | None = None, tolerance: float | None = None) -> AlgorithmConfig:
    """Master config of ``name`` with macro step ``step`` [s] (default DEFAULT_STEP[name]).

    For ``energy``, ``step`` is the nominal step: the first step, and the largest is ENERGY_MAX_STEPS times
    it; the steps are quantized (``EnergyConfig.quantize``) and no shorter than 1e-5 s. ``tolerance`` is its
    absolute [J] and relative energy-residual tolerance (default :func:`energy_tolerance` of ``step``). For
    ``iterative``, ``tolerance`` is the relative convergence tolerance (default 1e-8); the fixed-step
    non-iterative algorithms take none. Gauss-Seidel (and the energy algorithm's sweep) steps the layer,
    then the disc, then the controller.
    """
    if name not in ALGORITHM_NAMES:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHM_NAMES)}, got {name!r}")
    step = DEFAULT_STEP[name] if step is None else step
    if not step > 0:
        raise ValueError(f"step must be > 0 s, got {step}")
    if name == "energy":
        tol = energy_tolerance(step) if tolerance is None else tolerance
        return EnergyConfig(step_size=step, min_step_size=min(step, 1e-5), max_step_size=ENERGY_MAX_STEPS * step,
                            abs_tolerance=tol, rel_tolerance=tol, quantize=True, order=SWEEP_ORDER)
    if name == "iterative":
        return IterativeConfig(step, rel_tolerance=1e-8 if tolerance is None else tolerance)
    if tolerance is not None:
        raise ValueError(f"tolerance applies to 'energy' and 'iterative' only, got {tolerance} for {name!r}")
    if name == "gauss-seidel":
        return GaussSeidelConfig(step, order=SWEEP_ORDER)
    return JacobiConfig(step)


# ---------------------------------------------------------------------------- the master
def run_cosim(config: RollConfig = RollConfig(), algorithm: str = DEFAULT_ALGORITHM, step: float | None = None,
              tolerance: float | None = None, fmu_dir: Path | None = None, progress: Progress = None) -> RollResult:
    """Co-simulate Case 2 with the master's ``algorithm`` at macro step ``step`` [s] (default
    DEFAULT_STEP[algorithm]; ``tolerance`` as in :func:`algorithm_for`).

    Returns a RollResult (engine ``"cosim"``) with the reference's columns at the start and at the end of
    every accepted macro step, the snapshots at ``config.snapshot_times`` from the layer's surface arrays
    (``ux`` is not an FMU output: NaN, and ``x`` is the undeformed node position), and in ``extra``: the
    algorithm, mean ``macro_step_s``, ``macro_steps``, ``rejected_steps``, the ``bonds`` energy account and
    the ``step_sizes`` [s]. The FMUs in ``fmu_dir`` (default dist/fmu) are rebuilt first if stale.

    Accuracy (against the reference at its default step): Jacobi's error is dominated by the controller's
    one-step lag, F_c(t_k+1) = kp (x_d(t_k+1) - x_k) + kd (v_d(t_k+1) - v_k): the disc runs ahead by about
    v h, which shifts the contact patch against the nodes. Jacobi is unstable from 2 ms on (the
    Jacobi-coupled vertical contact mode loses its damping). Gauss-Seidel (layer, disc, controller) feeds
    the controller x_k+1 and has neither error.
    """
    fmu_dir = ensure_fmus(fmu_dir)
    algo = algorithm_for(algorithm, step, tolerance)
    system = softroll_system(fmu_dir, config)
    surface = _surface_variables(_n_top(system))
    experiment = Experiment(stop_time=config.stop_time, observe=tuple(SERIES_VARIABLES.values()) + ENERGY_VARIABLES,
                            record_steps=True, snapshot_times=tuple(config.snapshot_times) + _frame_times(config),
                            snapshot_observe=surface + POSE_VARIABLES)
    first: list[float] = []

    def report(t: float, stop: float) -> None:
        if not first:
            first.append(time.perf_counter())
        if progress is not None:
            progress(t, stop)

    start = time.perf_counter()
    result = simulate(system, algo, experiment, report)
    wall = time.perf_counter() - start
    return _roll_result(config, result, surface, wall, first[0] - start if first else 0.0)


def _frame_times(config: RollConfig) -> tuple[float, ...]:
    """Animation frame times [s]: every ``config.frame_interval`` from 0 to the stop time."""
    interval = getattr(config, "frame_interval", None)
    if not interval:
        return ()
    n = int(np.floor(config.stop_time / interval + 1e-9))
    return tuple(round(k * interval, 12) for k in range(n + 1))


def _snapshots(config: RollConfig, times: np.ndarray, values: dict[str, np.ndarray], n_top: int) -> list[Snapshot]:
    from softlayer import LayerModel

    x_nodes = LayerModel(config.layer).top_positions[:, 0]
    if len(x_nodes) != n_top:
        raise ValueError(f"config.layer gives {len(x_nodes)} top nodes, the layer FMU has {n_top}")
    out = []
    for k, t in enumerate(times):
        arrays = {q: np.array([values[f"layer.surface.{q}[{i}]"][k] for i in range(1, n_top + 1)])
                  for q in ("uy", "Fn", "Ft")}
        pose = np.array([values[name][k] for name in POSE_VARIABLES])
        out.append(Snapshot(float(t), x_nodes.copy(), np.full(n_top, np.nan), arrays["uy"], arrays["Fn"],
                            arrays["Ft"], pose))
    return out


def _energy(config: RollConfig, result: CosimResult, series: dict) -> dict:
    """Energy account of the co-simulation from the FMU outputs and the bond accounts [J].

    The layer's kinetic energy and the penalty springs' energy are not FMU outputs: the balance holds
    only where they are small (the disc at rest at the end of a run)."""
    values = result.values
    controller = result.bonds["actuator"].energy if "actuator" in result.bonds else 0.0
    gravity = -config.disc.weight * (series["y"][-1] - series["y"][0])
    kinetic = float(values["disc.kinetic_energy"][-1])
    elastic = float(values["layer.elastic_energy"][-1] - values["layer.elastic_energy"][0])
    dissipated = float(values["layer.dissipated_energy"][-1] - values["layer.dissipated_energy"][0])
    work = controller + gravity
    residual = work - kinetic - elastic - dissipated
    return {"input_work_J": work, "controller_work_J": controller, "gravity_work_J": gravity,
            "kinetic_J": kinetic, "elastic_J": elastic, "dissipated_J": dissipated, "residual_J": residual,
            "residual_rel": residual / abs(work) if work else 0.0,
            "coupling_residual_J": float(sum(b.residual for b in result.bonds.values()))}


def _series(config: RollConfig, t: np.ndarray, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The reference's columns from the FMU variables (NaN for a column no FMU variable maps to)."""
    series = {"t": np.asarray(t, float)}
    for column in SERIES_COLUMNS[1:]:
        variable = SERIES_VARIABLES.get(column)
        series[column] = values[variable] if variable else np.full(len(t), np.nan)
    series["sinkage"] = sinkage(config, series["y"])
    return series


def _roll_result(config: RollConfig, result: CosimResult, surface, wall: float, setup: float) -> RollResult:
    series = _series(config, result.time, result.values)
    n_top = len(surface) // 3
    taken = {round(s.t, 9): s for s in _snapshots(config, result.snapshot_time, result.snapshots, n_top)}
    snapshots = [taken[round(float(t), 9)] for t in sorted(config.snapshot_times)]
    frames = [taken[round(t, 9)] for t in _frame_times(config)]
    sizes = result.step_sizes
    extra = {
        "algorithm": result.algorithm,
        "macro_step_s": float(np.mean(sizes)) if len(sizes) else 0.0,
        "macro_steps": int(len(sizes)),
        "rejected_steps": len(result.rejected),
        "bonds": [{"name": b.name, "energy_J": b.energy, "residual_J": b.residual} for b in result.bonds.values()],
        "step_sizes": sizes.copy(),
        "iterations": int(np.sum(result.iterations)),
        "unconverged_steps": result.unconverged,
        "setup_s": setup,
    }
    return RollResult(config=config, series=series, snapshots=snapshots, frames=frames,
                      energy=_energy(config, result, series), wall_s=wall, steps=len(sizes), engine="cosim",
                      extra=extra)


# ---------------------------------------------------------------------------- libcosim
def write_osp_variant(fmu_dir: Path, config: RollConfig, step: float, folder: Path) -> Path:
    """``folder/OspSystemStructure.xml``: the written ``fmu_dir/OspSystemStructure.xml`` with BaseStepSize
    ``step`` [s] and the initial values of :func:`roll_parameters`; the FMUs and their
    ``*_OspModelDescription.xml`` are linked (or copied) beside it."""
    fmu_dir, folder = Path(fmu_dir).resolve(), Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for item in fmu_dir.iterdir():
        if item.suffix == ".fmu" or item.name.endswith("_OspModelDescription.xml"):
            target = folder / item.name
            if not target.exists():
                try:
                    os.symlink(item, target)
                except OSError:
                    shutil.copy(item, target)
    ET.register_namespace("", OSP_NS)
    o = f"{{{OSP_NS}}}"
    tree = ET.parse(fmu_dir / OSP_FILE)
    root = tree.getroot()
    root.find(f"{o}BaseStepSize").text = repr(float(step))
    values = roll_parameters(config)
    for simulator in root.iter(f"{o}Simulator"):
        initial = simulator.find(f"{o}InitialValues")
        if initial is None:
            initial = ET.SubElement(simulator, f"{o}InitialValues")
        for element in list(initial):
            initial.remove(element)
        for name, value in values[simulator.get("name")].items():
            kind = "Boolean" if isinstance(value, bool) else "Integer" if isinstance(value, int) else "Real"
            text = str(value).lower() if kind == "Boolean" else repr(value)
            ET.SubElement(ET.SubElement(initial, f"{o}InitialValue", variable=name), f"{o}{kind}", value=text)
    path = folder / OSP_FILE
    tree.write(path, xml_declaration=True, encoding="utf-8")
    return path


def run_libcosim(config: RollConfig = RollConfig(), step: float = 1e-3, algorithm: str = "fixedStep",
                 tolerance: float = 1e-4, fmu_dir: Path | None = None) -> RollResult:
    """Co-simulate Case 2 in libcosim (libcosimpy) on the same three FMUs.

    ``fixedStep``: libcosim's fixed-step algorithm loaded from a copy of the written OspSystemStructure.xml
    with BaseStepSize = ``step`` [s] (:func:`write_osp_variant`). ``ecco``: the system (simulators, initial
    values, connections and the four power bonds) is read from that file by :func:`cosim.osp.read_osp` and
    set up through libcosimpy's API with ECCO (initial step ``step``, abs/rel ``tolerance``, steps in
    [1e-5 s, 10 ms], libcosim's default gains), because the OSP parser of libcosimpy 0.0.6 accepts only one
    power bond per file (its bond-count check runs inside the loop over the bonds). The series hold every
    communication point; no snapshots (libcosim does not land on the snapshot times). ``extra`` holds
    ``macro_steps`` and ``step_sizes``.
    """
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    if algorithm not in ("fixedStep", "ecco"):
        raise ValueError(f"algorithm must be 'fixedStep' or 'ecco', got {algorithm!r}")
    if not step > 0:
        raise ValueError(f"step must be > 0 s, got {step}")
    log_output_level(CosimLogLevel.WARNING)
    fmu_dir = ensure_fmus(fmu_dir)
    with tempfile.TemporaryDirectory(prefix="softroll_osp_") as folder:
        path = write_osp_variant(fmu_dir, config, step, Path(folder))
        if algorithm == "fixedStep":
            from libcosimpy.CosimExecution import CosimExecution
            execution = CosimExecution.from_osp_config_file(str(path))
            index = {info.name.decode(): info.index for info in execution.slave_infos()}
        else:
            execution, index = _ecco_execution(read_osp(path), step, tolerance)
        smallest = step if algorithm == "fixedStep" else min(step, 1e-5)
        data, wall = _run_execution(execution, index, config.stop_time, int(config.stop_time / smallest) + 16)
        del execution
    series = _series(config, data.pop("t"), data)
    sizes = np.diff(series["t"])
    extra = {"algorithm": f"libcosim-{algorithm}", "macro_step_s": float(np.mean(sizes)), "macro_steps": len(sizes),
             "rejected_steps": 0, "bonds": [], "step_sizes": sizes}
    return RollResult(config=config, series=series, snapshots=[], frames=[], energy={}, wall_s=wall,
                      steps=len(sizes), engine="libcosim", extra=extra)


def _ecco_execution(system: System, step: float, tolerance: float):
    from libcosimpy.CosimAlgorithm import CosimAlgorithm, EccoParams
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    params = EccoParams(safety_factor=0.8, step_size=step, min_step_size=min(step, 1e-5),
                        max_step_size=max(step, 1e-2), min_change_rate=0.2, max_change_rate=1.5,
                        abs_tolerance=tolerance, rel_tolerance=tolerance, p_gain=0.2, i_gain=0.15)
    ecco = CosimAlgorithm.create_ecco_algorithm(params)
    execution = CosimExecution.from_algorithm(ecco)
    execution._softroll_algorithm = ecco               # keep the algorithm alive as long as the execution
    index = {name: execution.add_local_slave(CosimLocalSlave(str(c.fmu), name))
             for name, c in system.components.items()}
    refs = {name: {v.name.decode(): (v.reference, v.type) for v in execution.slave_variables(i)}
            for name, i in index.items()}
    setters = {bool: execution.boolean_initial_value, int: execution.integer_initial_value,
               float: execution.real_initial_value}
    for name, c in system.components.items():
        for var, value in c.parameters.items():
            if not setters[type(value)](index[name], refs[name][var][0], value):
                raise RuntimeError(f"libcosim refused the initial value {name}.{var} = {value!r}")
    for c in system.connections:
        src, dst = c.source, c.target
        if execution.connect_real_variables(index[src.instance], refs[src.instance][src.variable][0],
                                            index[dst.instance], refs[dst.instance][dst.variable][0]) < 0:
            raise RuntimeError(f"libcosim refused the connection {c}")
    # ECCO reads the bond inputs too: a variable must be exposed (here: observed) before libcosim reads it
    exposer = CosimObserver.create_time_series(buffer_size=2)
    execution.add_observer(exposer)
    execution._softroll_exposer = exposer
    for bond in system.bonds.values():
        e, f = bond.effort, bond.flow                 # effort side: out effort, in flow; flow side: the reverse
        a, b = e.source.instance, f.source.instance
        ports = ((a, e.source.variable), (a, f.target.variable), (b, f.source.variable), (b, e.target.variable))
        for inst, var in ports:
            exposer.start_time_series(index[inst], refs[inst][var][0], CosimVariableType.REAL)
        if ecco.add_power_bond(index[a], refs[a][e.source.variable][0], refs[a][f.target.variable][0],
                               index[b], refs[b][f.source.variable][0], refs[b][e.target.variable][0]) < 0:
            raise RuntimeError(f"libcosim refused the power bond {bond.name}")
    return execution, index


def _run_execution(execution, index: dict[str, int], stop_time: float,
                   max_samples: int) -> tuple[dict[str, np.ndarray], float]:
    """simulate_until(stop_time) with a time-series observer on the series variables; (data, wall [s]).

    libcosimpy 0.0.6 trims a sample list by counting step numbers equal to 0, so a read that starts at
    step 0 loses its last sample: steps 1..N are read from step 1 and step 0 on its own. (No last-value
    observer: it reads every variable of every FMU at every step, 600 surface variables of the layer.)
    """
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    variables = tuple(SERIES_VARIABLES.values())
    refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)} for name, i in index.items()}
    series = CosimObserver.create_time_series(buffer_size=max_samples)
    execution.add_observer(series)
    kinds = {}
    for name in variables:
        inst, var = name.split(".", 1)
        kinds[name] = CosimVariableType.INTEGER if var == "contact_node_count" else CosimVariableType.REAL
        series.start_time_series(index[inst], refs[inst][var], kinds[name])
    stop_ns = int(round(stop_time * 1e9))
    start = time.perf_counter()
    if not execution.simulate_until(stop_ns):
        raise RuntimeError(f"libcosim stopped before t = {stop_time} s")
    wall = time.perf_counter() - start
    data: dict[str, np.ndarray] = {}
    times = None
    for name in variables:
        inst, var = name.split(".", 1)
        ref, i = refs[inst][var], index[inst]
        read = (series.time_series_integer_samples if kinds[name] == CosimVariableType.INTEGER
                else series.time_series_real_samples)
        t0, _, v0 = read(i, ref, 0, 2)
        t, _, v = read(i, ref, 1, max_samples)
        t, v = list(t0) + list(t), list(v0) + list(v)
        if times is None:
            times = np.array(t, dtype=np.int64)
            if times[-1] < stop_ns or np.any(np.diff(times) <= 0):     # ECCO may end past stop_ns
                raise RuntimeError(f"libcosim time series ends at {times[-1]} ns, before {stop_ns} ns")
        data[name] = np.array(v, dtype=float)
    data["t"] = times / 1e9
    return data, wall
