"""Files a run leaves behind: the CSV time series, the JSON summary, Fig. 6, Fig. 7 and the animation."""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .figures import animate_roll, plot_fig6, plot_fig7
from .roll import RollResult
from .scenarios import SERIES_UNITS

__all__ = ["write_series_csv", "roll_summary", "write_roll_outputs", "write_json"]

CSV_COLUMNS = ("t", "x", "y", "theta", "vx", "vy", "omega", "p_x", "p_y", "L_z", "F_c", "x_d", "contact_nodes",
               "contact_width", "max_deformation", "F_x", "F_y", "tau", "sinkage")


def write_series_csv(series: dict, path: Path) -> Path:
    """CSV with a header row "name [unit]" and one row per time step."""
    data = np.column_stack([series[c] for c in CSV_COLUMNS])
    header = ",".join(f"{c} [{SERIES_UNITS[c]}]" for c in CSV_COLUMNS)
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.10g")
    return Path(path)


def _parameters(config) -> dict:
    return {"disc": asdict(config.disc), "layer": asdict(config.layer), "contact": asdict(config.contact),
            "x0_m": config.x0, "travel_m": config.travel, "duration_s": config.duration,
            "t_start_s": config.t_start, "stop_time_s": config.stop_time, "kp_N_per_m": config.kp,
            "kd_N_s_per_m": config.kd, "reference_step_s": config.step}


def roll_summary(result: RollResult, series_csv: str | None = None) -> dict:
    """The JSON summary of a Case 2 run; its keys are stable (other tools read them)."""
    s, e = result.series, result.energy
    return {
        "engine": result.engine,
        "algorithm": result.extra.get("algorithm", "bdf2-monolithic"),
        "duration_s": result.config.stop_time,
        "wall_s": result.wall_s,
        "steps": result.steps,
        "parameters": _parameters(result.config),
        "final": {"x_m": float(s["x"][-1]), "y_m": float(s["y"][-1]), "theta_rad": float(s["theta"][-1]),
                  "sinkage_mm": float(s["sinkage"][-1] * 1e3)},
        "energy": {k: float(e[k]) for k in ("input_work_J", "kinetic_J", "elastic_J", "dissipated_J",
                                            "residual_rel") if k in e},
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


def write_json(data: dict, target: str | None) -> None:
    """JSON to a file, or to stdout for '-'."""
    if target is None:
        return
    text = json.dumps(data, indent=2, default=float)
    if target == "-":
        print(text)
    else:
        Path(target).parent.mkdir(parents=True, exist_ok=True)
        Path(target).write_text(text + "\n")
