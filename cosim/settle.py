"""Case 1 dynamics: the disc released at rest touching the undeformed layer settles under its weight."""
from __future__ import annotations

import time
from typing import Callable, Optional

import numpy as np

from softlayer import solve_static

from .reference import SERIES_COLUMNS, MonolithicReference
from .scenarios import SettleConfig

__all__ = ["run_settle"]


def run_settle(config: SettleConfig = SettleConfig(),
               progress: Optional[Callable[[float, float], None]] = None) -> dict:
    """Release and settle over ``config.duration`` [s]; compare the final deformation with the static solver.

    Returns ``{"weight_N", "settled_mm", "static_mm", "rel_diff", "wall_s", "series"}``; ``series`` maps
    SERIES_COLUMNS to arrays (SI units) at every step.
    """
    ref = MonolithicReference(config.layer, config.contact, config.disc(), controller=None)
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
    static = solve_static(ref.model, config.contact, config.radius, config.position, config.weight)
    data = np.array(rows)
    series = {name: data[:, i] for i, name in enumerate(SERIES_COLUMNS)}
    settled = float(series["max_deformation"][-1])
    return {"weight_N": config.weight, "settled_mm": settled * 1e3, "static_mm": static.max_deformation * 1e3,
            "rel_diff": settled / static.max_deformation - 1.0, "wall_s": wall, "series": series}
