"""Typed results of the runs: Table I, settling, and a Case 2 roll (reference, co-simulation or libcosim)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from softroll.cosim.algorithms import to_ns

from .scenarios import RollConfig

__all__ = ["BondEnergy", "CosimStats", "EnergyAccount", "RollResult", "SettleResult", "Snapshot", "Table1Result",
           "Table1Row", "by_time"]


@dataclass
class Snapshot:
    """The top surface at time t [s]: node x [m], displacement u_x, u_y [m], normal and tangential nodal
    forces F_N, F_t [N], and the disc pose (x [m], y [m], theta [rad])."""

    t: float
    x: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    Fn: np.ndarray
    Ft: np.ndarray
    pose: np.ndarray

    @property
    def t_ns(self) -> int:
        """The snapshot time in integer nanoseconds, the key snapshots are matched by."""
        return to_ns(self.t)


def by_time(snapshots) -> dict[int, Snapshot]:
    """Snapshots by their time in integer nanoseconds."""
    return {s.t_ns: s for s in snapshots}


@dataclass
class EnergyAccount:
    """Energy account of a run since its start [J]: the input work (controller and gravity) equals the change
    in kinetic energy plus the change in stored energy (``elastic_J``) plus what was dissipated, to the
    ``residual_J``; ``residual_rel`` is the residual over the input work. ``coupling_residual_J`` (a
    co-simulation) is the sum of the power bonds' energy residuals; ``dissipated_by`` splits the
    dissipation by mechanism (the reference)."""

    input_work_J: float
    controller_work_J: float
    gravity_work_J: float
    kinetic_J: float
    elastic_J: float
    dissipated_J: float
    residual_J: float
    residual_rel: float
    coupling_residual_J: float | None = None
    dissipated_by: dict = field(default_factory=dict)


@dataclass
class BondEnergy:
    """One power bond of a co-simulation: energy transferred and accumulated energy residual [J]."""

    name: str
    energy_J: float
    residual_J: float


@dataclass
class CosimStats:
    """How a co-simulation ran: algorithm, mean macro step [s], macro steps, rejected steps, the bonds'
    energy account, every macro step size [s], fixed-point iterations, unconverged steps and the set-up
    wall time [s]."""

    algorithm: str
    macro_step_s: float
    macro_steps: int
    rejected_steps: int
    bonds: list[BondEnergy]
    step_sizes: np.ndarray
    iterations: int = 0
    unconverged_steps: int = 0
    setup_s: float = 0.0


@dataclass
class RollResult:
    """A Case 2 run: ``series`` maps the columns of :mod:`softroll.series` to arrays at every step (SI
    units); Fig. 7 ``snapshots``; animation ``frames`` every ``config.frame_interval``; its energy account
    (None where the engine gives none); wall time [s] and steps; ``engine`` (reference, cosim or libcosim)
    and ``algorithm``; ``cosim`` the co-simulation's statistics; ``cached`` and ``cache_file`` for a reference
    loaded from the cache."""

    config: RollConfig
    series: dict
    snapshots: list
    frames: list
    energy: EnergyAccount | None
    wall_s: float
    steps: int
    engine: str = "reference"
    algorithm: str = "bdf2-monolithic"
    cosim: CosimStats | None = None
    cached: bool = False
    cache_file: str | None = None


@dataclass
class SettleResult:
    """Case 1 dynamics: the disc of ``weight_N`` [N] settled to ``settled_mm`` [mm] of layer deformation;
    the static solver gives ``static_mm``; ``rel_diff`` = settled / static - 1; ``series`` as in a roll."""

    weight_N: float
    settled_mm: float
    static_mm: float
    rel_diff: float
    wall_s: float
    series: dict


@dataclass
class Table1Row:
    """One row of Table I: force [N], the paper's and the model's deformation [mm], their relative error,
    the contact nodes and the contact width [mm]."""

    force_N: float
    paper_mm: float
    model_mm: float
    rel_err: float
    contact_nodes: int
    contact_width_mm: float


@dataclass
class Table1Result:
    """Table I: its rows (the first at zero load), the fitted exponent n of F ~ delta^n, the largest and RMS
    relative errors, the penalty springs' penetration [mm] at the largest load, the parameters used and the
    wall time [s]."""

    parameters: dict
    rows: list[Table1Row]
    exponent: float
    max_rel_err: float
    rms_rel_err: float
    penetration_mm: float
    wall_s: float = 0.0
