"""Case 2 with the monolithic reference: time series, Fig. 7 snapshots and the energy account."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from .reference import SERIES_COLUMNS, MonolithicReference
from .scenarios import RollConfig

__all__ = ["RollResult", "Snapshot", "run_reference", "sinkage"]

Progress = Optional[Callable[[float, float], None]]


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


@dataclass
class RollResult:
    """A Case 2 run: ``series`` maps SERIES_COLUMNS (+ "sinkage") to arrays at every step (SI units)."""

    config: RollConfig
    series: dict
    snapshots: list
    frames: list          # Snapshots every config.frame_interval [s], for the animation
    energy: dict
    wall_s: float
    steps: int
    engine: str = "reference"
    extra: dict = field(default_factory=dict)


def sinkage(config: RollConfig, y: np.ndarray) -> np.ndarray:
    """Descent of the disc centre from first touch on the undeformed layer, (H + R) - y [m]."""
    return config.layer.thickness + config.disc.radius - np.asarray(y)


def _surface(ref: MonolithicReference) -> tuple:
    lay = ref.layer
    top = lay.top_displacement
    return (lay.model.top_positions[:, 0] + top[:, 0], top[:, 0].copy(), top[:, 1].copy(), lay.normal.copy(),
            lay.tangential.copy(), ref.q.copy())


def run_reference(config: RollConfig = RollConfig(), progress: Progress = None) -> RollResult:
    """Integrate Case 2 monolithically with step ``config.step`` [s] from the static equilibrium at x0.

    Snapshots at ``config.snapshot_times`` interpolate linearly between the two steps around each time;
    animation frames are taken every ``config.frame_interval``.
    ``progress(t, stop_time)`` is called every step.
    """
    ref = MonolithicReference(config.layer, config.contact, config.disc, config.controller())
    ref.start_at_equilibrium(config.x0)
    rows = [ref.record()]
    pending = sorted(config.snapshot_times)
    snapshots, frames = [], [Snapshot(0.0, *_surface(ref))]
    frame_every = max(1, int(round(config.frame_interval / config.step)))
    previous = _surface(ref)
    start = time.perf_counter()
    h = config.step
    for k in range(1, config.n_steps + 1):
        t0 = ref.t
        ref.step(min(h, config.stop_time - t0))
        rows.append(ref.record())
        if pending and pending[0] <= ref.t + h + 1e-12 or k % frame_every == 0:
            current = _surface(ref)
            while pending and pending[0] <= ref.t + 1e-12:
                t = pending.pop(0)
                w = (t - t0) / h if t > t0 else 0.0
                snapshots.append(Snapshot(t, *[(1 - w) * a + w * b for a, b in zip(previous, current)]))
            if k % frame_every == 0:
                frames.append(Snapshot(ref.t, *current))
            previous = current
        if progress is not None:
            progress(ref.t, config.stop_time)
    wall = time.perf_counter() - start
    data = np.array(rows, dtype=float)
    series = {name: data[:, i] for i, name in enumerate(SERIES_COLUMNS)}
    series["sinkage"] = sinkage(config, series["y"])
    return RollResult(config, series, sorted(snapshots, key=lambda s: s.t), frames, ref.energy(), wall,
                      config.n_steps)
