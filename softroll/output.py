"""Files a run leaves behind: the CSV time series, the JSON summary, Fig. 6, Fig. 7 and the animation.

Every file is written under a temporary name beside its target and renamed onto it (:func:`replacing`), so
a reader never sees a half-written file, and an interrupted run leaves the old file or the new one. JSON
has no NaN or Infinity: a non-finite number is written as ``null`` (:func:`dumps`). The output paths of a
command are checked before it computes anything (:func:`check_output_dir`, :func:`check_output_file`).
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np

from .results import RollResult
from .series import COLUMNS

__all__ = ["OutputPathError", "check_output_dir", "check_output_file", "discard", "dumps", "replacing",
           "roll_summary", "to_json", "write_json", "write_roll_outputs", "write_series_csv", "write_text"]

_TEMP_NAMES = itertools.count()


class OutputPathError(ValueError):
    """An output path cannot be written: an existing file where a folder is wanted, a folder where a file is
    wanted, or a parent that is not a writable folder."""


def _writable_ancestor(path: Path, option: str) -> None:
    """The nearest existing ancestor of ``path`` must be a writable folder (the rest is created)."""
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise OutputPathError(f"{option} {path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputPathError(f"{option} {path}: {parent} is not writable")


def check_output_dir(path: str | Path, option: str = "--out") -> Path:
    """``path`` as a folder a run can write into (existing or to be created); OutputPathError naming
    ``option`` otherwise. Nothing is created."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise OutputPathError(f"{option} {path}: exists and is not a folder")
        if not os.access(path, os.W_OK | os.X_OK):
            raise OutputPathError(f"{option} {path}: the folder is not writable")
        return path
    _writable_ancestor(path, option)
    return path


def check_output_file(path: str | Path | None, option: str = "--json") -> None:
    """``path`` as a file a run can write (None and '-', stdout, pass); OutputPathError naming ``option``
    otherwise. Nothing is created."""
    if path is None or str(path) == "-":
        return
    path = Path(path)
    if path.is_dir():
        raise OutputPathError(f"{option} {path}: is a folder, not a file")
    if path.exists() or path.is_symlink():
        if not os.access(path.parent, os.W_OK | os.X_OK):
            raise OutputPathError(f"{option} {path}: its folder {path.parent} is not writable")
        return
    _writable_ancestor(path, option)


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix, so that writers choosing a format by suffix work) that
    replaces ``path`` when the block succeeds and is removed when it fails: ``path`` is never half-written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}-{next(_TEMP_NAMES)}.part{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file (:func:`replacing`)."""
    with replacing(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def discard(*paths: str | Path | None) -> None:
    """Remove the files ``paths`` (None and '-' skipped): a run removes its old summary before it writes
    anything, so that an interrupted run never leaves new files beside a summary that claims them."""
    for path in paths:
        if path is not None and str(path) != "-":
            Path(path).unlink(missing_ok=True)


def write_series_csv(series: dict, path: Path) -> Path:
    """CSV with a header row "name [unit]" (the columns of :mod:`softroll.series`) and one row per step."""
    data = np.column_stack([series[c.name] for c in COLUMNS])
    header = ",".join(f"{c.name} [{c.unit}]" for c in COLUMNS)
    with replacing(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=header, comments="", fmt="%.10g")
    return Path(path)


def _parameters(config) -> dict:
    return {"disc": dataclasses.asdict(config.disc), "layer": dataclasses.asdict(config.layer),
            "contact": dataclasses.asdict(config.contact), "x0_m": config.x0, "travel_m": config.travel,
            "duration_s": config.duration, "t_start_s": config.t_start, "stop_time_s": config.stop_time,
            "kp_N_per_m": config.kp, "kd_N_s_per_m": config.kd, "reference_step_s": config.step}


def _energy(result: RollResult) -> dict:
    """The energy account of the summary; ``residual_rel`` (residual over the input work) is None where the
    input work is at round-off (a disc at rest): ``residual_J`` is the measure then."""
    from .compare import at_roundoff, natural_scales

    e = result.energy
    if e is None:
        return {}
    out = {k: getattr(e, k) for k in ("input_work_J", "kinetic_J", "elastic_J", "dissipated_J", "residual_J")}
    at_rest = at_roundoff(e.input_work_J, natural_scales(result.config)["energy"])
    out["residual_rel"] = None if at_rest else e.residual_rel
    return out


def roll_summary(result: RollResult, series_csv: str | None = None) -> dict:
    """The JSON summary of a Case 2 run; its keys are stable (other tools read them)."""
    s = result.series
    return {
        "engine": result.engine,
        "algorithm": result.algorithm,
        "duration_s": result.config.stop_time,
        "wall_s": result.wall_s,
        "steps": result.steps,
        "parameters": _parameters(result.config),
        "final": {"x_m": float(s["x"][-1]), "y_m": float(s["y"][-1]), "theta_rad": float(s["theta"][-1]),
                  "sinkage_mm": float(s["sinkage"][-1] * 1e3)},
        "energy": _energy(result),
        "controller": {"max_tracking_error_m": float(np.max(np.abs(s["x_d"] - s["x"])))},
        "series_csv": series_csv,
    }


def write_roll_outputs(result: RollResult, out_dir: Path, prefix: str = "roll", animate: bool = True) -> dict:
    """CSV, Fig. 6, Fig. 7 and (optionally) the GIF into ``out_dir``; returns {kind: path}."""
    from .figures import animate_roll, plot_fig6, plot_fig7

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = result.config
    paths = {"csv": write_series_csv(result.series, out_dir / f"{prefix}_series.csv"),
             "fig6": plot_fig6(result.series, out_dir / f"{prefix}_fig6_momentum.png"),
             "fig7": plot_fig7(result.snapshots, cfg.disc.radius, cfg.layer.thickness,
                               out_dir / f"{prefix}_fig7_snapshots.png")}
    if animate and result.frames:
        paths["gif"] = animate_roll(result.frames, cfg.disc.radius, cfg.layer.thickness, out_dir / f"{prefix}.gif")
    return paths


def to_json(data) -> object:
    """``data`` with dataclasses as dicts and numpy values as Python numbers and lists."""
    if dataclasses.is_dataclass(data) and not isinstance(data, type):
        return {f.name: to_json(getattr(data, f.name)) for f in dataclasses.fields(data)}
    if isinstance(data, dict):
        return {k: to_json(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [to_json(v) for v in data]
    if isinstance(data, np.ndarray):
        return data.tolist()
    if isinstance(data, np.generic):
        return data.item()
    if isinstance(data, Path):
        return str(data)
    return data


def _finite(data):
    """``data`` (JSON types) with every non-finite float as None."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: _finite(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_finite(v) for v in data]
    return data


def dumps(data) -> str:
    """Strict JSON of ``data`` (:func:`to_json`), indented; a NaN or an infinity is written as ``null``."""
    return json.dumps(_finite(to_json(data)), indent=2, allow_nan=False)


def write_json(data, target: str | Path | None) -> None:
    """JSON of ``data`` (:func:`dumps`) to a file (through a temporary one), or to stdout for '-'."""
    if target is None:
        return
    text = dumps(data)
    if str(target) == "-":
        print(text)
    else:
        write_text(target, text + "\n")
