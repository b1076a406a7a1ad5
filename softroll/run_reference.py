"""Case 2 with the monolithic reference: time series, Fig. 7 snapshots, animation frames, energy account."""
from __future__ import annotations

import time
from typing import Callable, Optional

import numpy as np

from .monolithic import MonolithicReference
from .results import RollResult, Snapshot
from .scenarios import RollConfig
from .series import RECORDED

__all__ = ["run_reference", "series_from_rows", "sinkage"]

Progress = Optional[Callable[[float, float], None]]


def sinkage(config: RollConfig, y: np.ndarray) -> np.ndarray:
    """Descent of the disc centre from first touch on the undeformed layer, (H + R) - y [m]."""
    return config.layer.thickness + config.disc.radius - np.asarray(y)


def series_from_rows(rows: list[dict[str, float]]) -> dict[str, np.ndarray]:
    """The recorded columns as arrays, from one :meth:`MonolithicReference.record` per step."""
    return {name: np.array([row[name] for row in rows], dtype=float) for name in RECORDED}


def _surface(ref: MonolithicReference) -> tuple:
    lay = ref.layer
    top = lay.top_displacement
    return (lay.model.top_positions[:, 0] + top[:, 0], top[:, 0].copy(), top[:, 1].copy(), lay.normal.copy(),
            lay.tangential.copy(), ref.q.copy())


def run_reference(config: RollConfig = RollConfig(), progress: Progress = None) -> RollResult:
    """Integrate Case 2 monolithically with step ``config.step`` [s] from the static equilibrium at x0.

    Snapshots at ``config.snapshot_times`` interpolate linearly between the two steps around each time;
    animation frames are taken every ``config.frame_interval``. ``progress(t, stop_time)`` is called every
    step.

    The layer's range of validity is checked at the start and at every step (``softlayer.validity``): a disc
    weight or pose beyond the small-strain range raises ``ExcessiveIndentationError`` (a ``ModelRangeError``) naming
    the load; a disc centre that leaves the layer's x range is stated once, as a ``LayerEdgeWarning``.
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
    series = series_from_rows(rows)
    series["sinkage"] = sinkage(config, series["y"])
    return RollResult(config, series, sorted(snapshots, key=lambda s: s.t), frames, ref.energy(), wall,
                      config.n_steps)
