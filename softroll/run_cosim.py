"""Case 2 as a co-simulation of the three FMUs by the master of ``cosim``.

:func:`run_cosim` builds the system of :func:`softroll.fmus.case2_system` (every FMU parameter from the
:class:`RollConfig`, the consistent initial equilibrium included), co-simulates it and maps the FMU outputs
onto the columns of :mod:`softroll.series`, so that :func:`softroll.compare.compare` can put it beside the
monolithic reference.

Example::

    result = run_cosim(RollConfig(), "jacobi", step=1e-3)
    result.series["x"], result.snapshots[0].Fn, result.cosim.bonds
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from cosim import ALGORITHMS, AlgorithmConfig, CosimResult, Experiment, System, simulate
from cosim.algorithms import EnergyConfig, GaussSeidelConfig, IterativeConfig, JacobiConfig, to_ns

from .build import ensure_fmus
from .fmus import case2_system
from .results import BondEnergy, CosimStats, EnergyAccount, RollResult, Snapshot, by_time
from .run_reference import sinkage
from .scenarios import (COSIM_STEP, DEFAULT_ALGORITHM, ENERGY_MAX_STEPS, ENERGY_TOLERANCE, ITERATIVE_TOLERANCE,
                        SWEEP_ORDER, RollConfig)
from .series import RECORDED, fmu_variables

__all__ = ["algorithm_for", "energy_tolerance", "fmu_series", "run_cosim"]

Progress = Optional[Callable[[float, float], None]]
ENERGY_VARIABLES = ("disc.kinetic_energy", "layer.elastic_energy", "layer.dissipated_energy")
POSE_VARIABLES = ("disc.contact.x", "disc.contact.y", "disc.contact.theta")


def energy_tolerance(step: float) -> float:
    """Default energy-residual tolerance (abs [J] and rel) of the energy algorithm at nominal step ``step`` [s]:
    ENERGY_TOLERANCE at its default step, scaled by step^2. A step's residual grows as h^2, so the steps the
    controller picks then scale with ``step``, and halving ``step`` halves them all."""
    return ENERGY_TOLERANCE * (step / COSIM_STEP["energy"]) ** 2


def algorithm_for(name: str, step: float | None = None, tolerance: float | None = None) -> AlgorithmConfig:
    """Master config of algorithm ``name`` (a key of ``cosim.ALGORITHMS``) for Case 2 at macro step ``step``
    [s] (default ``COSIM_STEP[name]``).

    For ``energy``, ``step`` is the nominal step: the first step, and the largest is ENERGY_MAX_STEPS times
    it; the steps are quantized and no shorter than 1e-5 s. ``tolerance`` is its absolute [J] and relative
    energy-residual tolerance (default :func:`energy_tolerance` of ``step``). For ``iterative``,
    ``tolerance`` is the relative convergence tolerance (default ITERATIVE_TOLERANCE); the fixed-step non-iterative
    algorithms take none. Gauss-Seidel (and the energy algorithm's sweep) steps the layer, then the disc,
    then the controller.
    """
    if name not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {name!r}")
    step = COSIM_STEP[name] if step is None else step
    if not step > 0:
        raise ValueError(f"step must be > 0 s, got {step}")
    config_type = ALGORITHMS[name][0]
    if config_type is EnergyConfig:
        tol = energy_tolerance(step) if tolerance is None else tolerance
        return EnergyConfig(step_size=step, min_step_size=min(step, 1e-5), max_step_size=ENERGY_MAX_STEPS * step,
                            abs_tolerance=tol, rel_tolerance=tol, quantize=True, order=SWEEP_ORDER)
    if config_type is IterativeConfig:
        return IterativeConfig(step, rel_tolerance=ITERATIVE_TOLERANCE if tolerance is None else tolerance)
    if tolerance is not None:
        raise ValueError(f"tolerance applies to 'energy' and 'iterative' only, got {tolerance} for {name!r}")
    if config_type is GaussSeidelConfig:
        return GaussSeidelConfig(step, order=SWEEP_ORDER)
    return JacobiConfig(step)


def _n_top(system: System) -> int:
    return sum(v.name.startswith("surface.uy[") for v in system.model_description("layer").modelVariables)


def _surface_variables(n_top: int) -> tuple[str, ...]:
    return tuple(f"layer.surface.{q}[{i}]" for q in ("uy", "Fn", "Ft") for i in range(1, n_top + 1))


def run_cosim(config: RollConfig = RollConfig(), algorithm: str = DEFAULT_ALGORITHM, step: float | None = None,
              tolerance: float | None = None, fmu_dir: Path | None = None, progress: Progress = None) -> RollResult:
    """Co-simulate Case 2 with the master's ``algorithm`` at macro step ``step`` [s] (default
    ``COSIM_STEP[algorithm]``; ``tolerance`` as in :func:`algorithm_for`).

    Returns a RollResult (engine ``"cosim"``) with the columns of :mod:`softroll.series` at the start and at
    the end of every accepted macro step, the snapshots at ``config.snapshot_times`` from the layer's surface
    arrays (``ux`` is not an FMU output: NaN, and ``x`` is the undeformed node position), and the
    co-simulation's statistics in ``cosim``. The FMUs in ``fmu_dir`` (default
    :func:`softroll.build.default_fmu_dir`) are rebuilt first if stale.

    Accuracy (against the reference at its default step): Jacobi's error is dominated by the controller's
    one-step lag, F_c(t_k+1) = kp (x_d(t_k+1) - x_k) + kd (v_d(t_k+1) - v_k): the disc runs ahead by about
    v h, which shifts the contact patch against the nodes. Jacobi is unstable from 2 ms on (the
    Jacobi-coupled vertical contact mode loses its damping). Gauss-Seidel (layer, disc, controller) feeds
    the controller x_k+1 and has neither error.
    """
    algo = algorithm_for(algorithm, step, tolerance)
    fmu_dir = ensure_fmus(fmu_dir)
    system = case2_system(fmu_dir, config)
    surface = _surface_variables(_n_top(system))
    experiment = Experiment(stop_time=config.stop_time,
                            observe=tuple(fmu_variables().values()) + ENERGY_VARIABLES, record_steps=True,
                            snapshot_times=tuple(config.snapshot_times) + config.frame_times,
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
    return _roll_result(config, result, len(surface) // 3, wall, first[0] - start if first else 0.0)


def _snapshots(config: RollConfig, times: np.ndarray, values: dict[str, np.ndarray], n_top: int) -> list[Snapshot]:
    from softlayer.mesh import QuadMesh

    layer = config.layer
    mesh = QuadMesh(layer.length, layer.thickness, layer.nx, layer.ny)
    x_nodes = mesh.nodes[mesh.top_nodes, 0]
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


def _energy(config: RollConfig, result: CosimResult, series: dict) -> EnergyAccount:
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
    return EnergyAccount(input_work_J=work, controller_work_J=controller, gravity_work_J=gravity, kinetic_J=kinetic,
                         elastic_J=elastic, dissipated_J=dissipated, residual_J=residual,
                         residual_rel=residual / abs(work) if work else 0.0,
                         coupling_residual_J=float(sum(b.residual for b in result.bonds.values())))


def fmu_series(config: RollConfig, t: np.ndarray, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The columns of :mod:`softroll.series` from the FMU variables (NaN for a column no FMU outputs)."""
    variables = fmu_variables()
    series = {"t": np.asarray(t, float)}
    for column in RECORDED[1:]:
        variable = variables.get(column)
        series[column] = values[variable] if variable else np.full(len(t), np.nan)
    series["sinkage"] = sinkage(config, series["y"])
    return series


def _roll_result(config: RollConfig, result: CosimResult, n_top: int, wall: float, setup: float) -> RollResult:
    series = fmu_series(config, result.time, result.values)
    taken = by_time(_snapshots(config, result.snapshot_time, result.snapshots, n_top))
    snapshots = [taken[to_ns(t)] for t in sorted(config.snapshot_times)]
    frames = [taken[to_ns(t)] for t in config.frame_times]
    sizes = result.step_sizes
    stats = CosimStats(
        algorithm=result.algorithm, macro_step_s=float(np.mean(sizes)) if len(sizes) else 0.0,
        macro_steps=int(len(sizes)), rejected_steps=len(result.rejected),
        bonds=[BondEnergy(b.name, b.energy, b.residual) for b in result.bonds.values()],
        step_sizes=sizes.copy(), iterations=int(np.sum(result.iterations)), unconverged_steps=result.unconverged,
        setup_s=setup)
    return RollResult(config=config, series=series, snapshots=snapshots, frames=frames,
                      energy=_energy(config, result, series), wall_s=wall, steps=len(sizes), engine="cosim",
                      algorithm=result.algorithm, cosim=stats)
