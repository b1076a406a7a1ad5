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
import re
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Optional

import numpy as np

from .results import RollResult
from .series import COLUMNS

__all__ = ["OWN_PACKAGES", "OutputPathError", "Tally", "WEIGHTS", "check_output_dir", "check_output_file", "discard",
           "dumps", "error_text", "own_class", "replacing", "roll_outputs_weight", "roll_summary", "to_json",
           "write_json", "write_roll_outputs", "write_series_csv", "write_text"]

_TEMP_NAMES = itertools.count()


#: the packages whose exception and warning classes a message names: Python's own names (TypeError, UserWarning)
#: tell a user nothing that the text does not, and are printed only with ``--debug`` (in the traceback)
OWN_PACKAGES = ("softlayer", "softroll", "cosim", "disc", "controller", "fmu_src")


def own_class(cls: type) -> bool:
    """Whether the exception or warning class ``cls`` is one of softroll's own (OWN_PACKAGES)."""
    return cls.__module__.split(".")[0] in OWN_PACKAGES


def error_text(exc: BaseException) -> str:
    """``exc`` in one line for a message: ``Name: text`` for a class of softroll's own (DivergenceError,
    FmuCallError, ExcessiveIndentationError), the text alone for Python's own ("(no message)" where it has
    none)."""
    text = re.sub(r"\s*\n\s*", "; ", str(exc).strip())
    if own_class(type(exc)):
        return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return text or "(no message)"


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


#: the work of each file a run writes, in steps of about 10 ms on a calm machine (the weights of a
#: :class:`Tally`): the CSV, the figures, a frame of the GIF and the GIF's encoding
WEIGHTS = {"csv": 5, "fig6": 25, "fig7": 130, "frame": 1, "gif": 25, "overlay": 60, "nodal_forces": 90,
           "text": 1}


class Tally:
    """The progress of a command's files: weighted steps (:data:`WEIGHTS`) toward a total known in advance.
    ``report(done, total, label)`` [steps] is called as each file starts (``label`` names it) and as work on it
    is done; without ``report`` the tally only counts."""

    def __init__(self, total: float, report: Optional[Callable[[float, float, str], None]] = None):
        self.total, self.done, self.label, self.report = float(total), 0.0, "", report

    def start(self, label: str) -> None:
        """Begin the file ``label``."""
        self.label = label
        if self.report is not None:
            self.report(min(self.done, self.total), self.total, label)

    def add(self, steps: float) -> None:
        """``steps`` of the current file are done."""
        self.done += steps
        if self.report is not None:
            self.report(min(self.done, self.total), self.total, self.label)

    def write(self, kind: str, path: Path, write: Callable[[Path], Path]) -> Path:
        """Write the file ``path`` of ``kind`` (a key of :data:`WEIGHTS`) by ``write(path)``, counted."""
        self.start(Path(path).name)
        done = write(path)
        self.add(WEIGHTS[kind])
        return done


def roll_outputs_weight(config, animate: bool = True) -> int:
    """The steps of :func:`write_roll_outputs` for a run of ``config`` (a RollConfig) [steps]."""
    frames = len(config.frame_times) if animate else 0
    return WEIGHTS["csv"] + WEIGHTS["fig6"] + WEIGHTS["fig7"] + (frames * WEIGHTS["frame"] + WEIGHTS["gif"]
                                                                   if frames else 0)


def write_roll_outputs(result: RollResult, out_dir: Path, prefix: str = "roll", animate: bool = True,
                       tally: Tally | None = None) -> dict:
    """CSV, Fig. 6, Fig. 7 and (optionally) the GIF into ``out_dir``, each counted on ``tally`` (its total
    :func:`roll_outputs_weight` of them); returns {kind: path}."""
    from .figures import animate_roll, plot_fig6, plot_fig7

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = result.config
    tally = tally or Tally(roll_outputs_weight(cfg, animate))
    paths = {"csv": tally.write("csv", out_dir / f"{prefix}_series.csv",
                                lambda path: write_series_csv(result.series, path)),
             "fig6": tally.write("fig6", out_dir / f"{prefix}_fig6_momentum.png",
                                 lambda path: plot_fig6(result.series, path)),
             "fig7": tally.write("fig7", out_dir / f"{prefix}_fig7_snapshots.png",
                                 lambda path: plot_fig7(result.snapshots, cfg.disc.radius, cfg.layer.thickness, path))}
    if animate and result.frames:
        frame = lambda done, total: tally.add(WEIGHTS["frame"])      # noqa: E731
        paths["gif"] = tally.write("gif", out_dir / f"{prefix}.gif", lambda path: animate_roll(
            result.frames, cfg.disc.radius, cfg.layer.thickness, path, progress=frame))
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
