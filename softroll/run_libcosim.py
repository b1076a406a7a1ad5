"""Case 2 in libcosim (libcosimpy), an independent co-simulation engine, on the same three FMUs."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from softroll.cosim import DivergenceError, System, read_osp
from softroll.softlayer.validity import FLY_OFF_CLEARANCE, pose_cause

from .build import ensure_fmus
from .fmus import OSP_FILE, case2_system, write_osp_file
from .results import CosimStats, RollResult
from .run_cosim import fmu_series
from .scenarios import RollConfig
from .series import fmu_variables

__all__ = ["ECCO_MAX_STEP", "ECCO_MIN_STEP", "run_libcosim"]

#: ECCO's step range [s]: its steps lie in [min(step, ECCO_MIN_STEP), max(step, ECCO_MAX_STEP)]
ECCO_MIN_STEP, ECCO_MAX_STEP = 1e-5, 1e-2


def run_libcosim(config: RollConfig = RollConfig(), step: float = 1e-3, algorithm: str = "fixedStep",
                 tolerance: float = 1e-4, fmu_dir: Path | None = None) -> RollResult:
    """Co-simulate Case 2 in libcosim (libcosimpy) on the same three FMUs.

    ``fixedStep``: libcosim's fixed-step algorithm loaded from the ``OspSystemStructure.xml`` of ``config``
    with BaseStepSize = ``step`` [s] (:func:`softroll.fmus.write_osp_file`). ``ecco``: the system (simulators,
    initial values, connections and the four power bonds) is read from that file by :func:`cosim.read_osp` and
    set up through libcosimpy's API with ECCO (initial step ``step``, abs/rel ``tolerance``, steps in
    [ECCO_MIN_STEP, ECCO_MAX_STEP], libcosim's default gains), because the OSP parser of libcosimpy 0.0.6
    accepts only one power bond per file (its bond-count check runs inside the loop over the bonds). The series
    hold every communication point; no snapshots (libcosim does not land on the snapshot times); ``cosim``
    holds the macro steps and their sizes.

    libcosim runs the whole experiment at once, so its result is checked afterwards: the first communication
    point whose disc pose lies outside what the layer model covers (``softlayer.validity.pose_cause``: not
    finite, off the layer, flown off) raises ``cosim.DivergenceError`` (without a partial result).

    A run of more steps than ``scenarios.MAX_STEPS`` (ECCO: at its smallest step, for which the samples are
    held), or of more internal steps of the layer, is refused before any work (ValueError).
    """
    if algorithm not in ("fixedStep", "ecco"):
        raise ValueError(f"algorithm must be 'fixedStep' or 'ecco', got {algorithm!r}")
    if not step > 0:
        raise ValueError(f"step must be > 0 s, got {step}")
    if algorithm == "fixedStep":
        smallest = step
        config.check_cosim_steps(step)
    else:
        smallest = min(step, ECCO_MIN_STEP)
        config.check_cosim_steps(smallest, max(step, ECCO_MAX_STEP), name=f"min(step, {ECCO_MIN_STEP:g} s)")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    fmu_dir = ensure_fmus(fmu_dir, nx=config.layer.nx)
    with tempfile.TemporaryDirectory(prefix="softroll_osp_") as folder:
        path = write_osp_file(case2_system(fmu_dir, config, step), Path(folder) / OSP_FILE)
        if algorithm == "fixedStep":
            from libcosimpy.CosimExecution import CosimExecution
            execution = CosimExecution.from_osp_config_file(str(path))
            index = {info.name.decode(): info.index for info in execution.slave_infos()}
        else:
            execution, index = _ecco_execution(read_osp(path), step, tolerance)
        data, wall = _run_execution(execution, index, config.stop_time, int(config.stop_time / smallest) + 16)
        del execution
    series = fmu_series(config, data.pop("t"), data)
    sizes = np.diff(series["t"])
    _check_poses(config, series, f"libcosim-{algorithm}", step)
    stats = CosimStats(algorithm=f"libcosim-{algorithm}", macro_step_s=float(np.mean(sizes)),
                       macro_steps=len(sizes), rejected_steps=0, bonds=[], step_sizes=sizes)
    return RollResult(config=config, series=series, snapshots=[], frames=[], energy=None, wall_s=wall,
                      steps=len(sizes), engine="libcosim", algorithm=stats.algorithm, cosim=stats)


def _check_poses(config: RollConfig, series: dict[str, np.ndarray], algorithm: str, step: float) -> None:
    """DivergenceError at the first communication point whose pose ``pose_cause`` refuses."""
    layer, radius = config.layer, config.disc.radius
    x, y, theta = series["x"], series["y"], series["theta"]
    with np.errstate(invalid="ignore"):
        suspect = ~(np.isfinite(x) & np.isfinite(y) & np.isfinite(theta) & (x >= 0.0) & (x <= layer.length)
                    & (y - layer.thickness - radius <= FLY_OFF_CLEARANCE * layer.thickness))
    for k in np.flatnonzero(suspect):
        cause = pose_cause(layer, radius, (x[k], y[k], theta[k]))
        if cause:
            t = series["t"]
            raise DivergenceError(algorithm, float(t[k]), float(t[k] - t[k - 1]) if k else 0.0, step, cause)


def _ecco_execution(system: System, step: float, tolerance: float):
    from libcosimpy.CosimAlgorithm import CosimAlgorithm, EccoParams
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    params = EccoParams(safety_factor=0.8, step_size=step, min_step_size=min(step, ECCO_MIN_STEP),
                        max_step_size=max(step, ECCO_MAX_STEP), min_change_rate=0.2, max_change_rate=1.5,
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

    variables = tuple(fmu_variables().values())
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
