"""Files a run leaves behind: the CSV time series, the JSON summary, Fig. 6, Fig. 7 and the animation."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from .figures import animate_roll, plot_fig6, plot_fig7
from .results import RollResult
from .series import COLUMNS

__all__ = ["roll_summary", "to_json", "write_json", "write_roll_outputs", "write_series_csv"]


def write_series_csv(series: dict, path: Path) -> Path:
    """CSV with a header row "name [unit]" (the columns of :mod:`softroll.series`) and one row per step."""
    data = np.column_stack([series[c.name] for c in COLUMNS])
    header = ",".join(f"{c.name} [{c.unit}]" for c in COLUMNS)
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.10g")
    return Path(path)


def _parameters(config) -> dict:
    return {"disc": dataclasses.asdict(config.disc), "layer": dataclasses.asdict(config.layer),
            "contact": dataclasses.asdict(config.contact), "x0_m": config.x0, "travel_m": config.travel,
            "duration_s": config.duration, "t_start_s": config.t_start, "stop_time_s": config.stop_time,
            "kp_N_per_m": config.kp, "kd_N_s_per_m": config.kd, "reference_step_s": config.step}


def roll_summary(result: RollResult, series_csv: str | None = None) -> dict:
    """The JSON summary of a Case 2 run; its keys are stable (other tools read them)."""
    s, e = result.series, result.energy
    energy = {} if e is None else {k: getattr(e, k) for k in ("input_work_J", "kinetic_J", "elastic_J",
                                                               "dissipated_J", "residual_rel")}
    return {
        "engine": result.engine,
        "algorithm": result.algorithm,
        "duration_s": result.config.stop_time,
        "wall_s": result.wall_s,
        "steps": result.steps,
        "parameters": _parameters(result.config),
        "final": {"x_m": float(s["x"][-1]), "y_m": float(s["y"][-1]), "theta_rad": float(s["theta"][-1]),
                  "sinkage_mm": float(s["sinkage"][-1] * 1e3)},
        "energy": energy,
        "controller": {"max_tracking_error_m": float(np.max(np.abs(s["x_d"] - s["x"])))},
        "series_csv": series_csv,
    }


def write_roll_outputs(result: RollResult, out_dir: Path, prefix: str = "roll", animate: bool = True) -> dict:
    """CSV, Fig. 6, Fig. 7 and (optionally) the GIF into ``out_dir``; returns {kind: path}."""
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
    return data


def write_json(data, target: str | None) -> None:
    """JSON of ``data`` (dataclasses included) to a file, or to stdout for '-'."""
    if target is None:
        return
    text = json.dumps(to_json(data), indent=2)
    if target == "-":
        print(text)
    else:
        Path(target).parent.mkdir(parents=True, exist_ok=True)
        Path(target).write_text(text + "\n")
