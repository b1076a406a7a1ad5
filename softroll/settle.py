"""Case 1 dynamics: the disc released at rest touching the undeformed layer settles under its weight."""
from __future__ import annotations

import time
from typing import Callable, Optional

from softroll.softlayer import solve_static

from .monolithic import MonolithicReference
from .results import SettleResult
from .run_reference import series_from_rows
from .scenarios import SettleConfig

__all__ = ["run_settle"]


def run_settle(config: SettleConfig = SettleConfig(),
               progress: Optional[Callable[[float, float], None]] = None) -> SettleResult:
    """Release and settle over ``config.duration`` [s]; compare the final deformation with the static solver.
    ``progress(t, duration)`` is called every step.

    The static solution comes first: a weight that sinks the disc beyond the layer's small-strain range
    raises ``softlayer.validity.ExcessiveIndentationError`` (a ValueError) naming the weight, before the
    dynamics."""
    ref = MonolithicReference(config.layer, config.contact, config.disc(), controller=None)
    static = solve_static(ref.model, config.contact, config.radius, config.position, config.weight)
    ref.start_touching(config.position)
    rows = [ref.record()]
    start = time.perf_counter()
    n_steps = int(round(config.duration / config.step))
    for _ in range(n_steps):
        ref.step(config.step)
        rows.append(ref.record())
        if progress is not None:
            progress(ref.t, config.duration)
    wall = time.perf_counter() - start
    series = series_from_rows(rows)
    settled = float(series["max_deformation"][-1])
    return SettleResult(config.weight, settled * 1e3, static.max_deformation * 1e3,
                        settled / static.max_deformation - 1.0, wall, series)
