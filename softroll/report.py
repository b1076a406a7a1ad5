"""The co-simulation runs of the CLI: Case 2 against the cached reference, and the demo's report folder."""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable, Optional

from .build import ensure_fmus
from .cache import cache_dir, cached_reference
from .compare import compare
from .figures import plot_fig5, plot_overlay
from .output import roll_summary, to_json, write_roll_outputs
from .results import Table1Result
from .run_cosim import algorithm_for, run_cosim
from .scenarios import DEFAULT_ALGORITHM, RollConfig
from .table1 import format_table1, run_table1

__all__ = ["run_cosim_against_reference", "run_demo"]

ProgressFactory = Callable[[float, str], Callable]


def run_cosim_against_reference(config: RollConfig, algorithm: str, step: float, tolerance: Optional[float],
                                out_dir: Path, progress: Optional[ProgressFactory] = None) -> tuple:
    """Co-simulate Case 2, compare it with the (cached) reference and plot the overlay.

    Returns (cosim RollResult, reference RollResult, the JSON keys the co-simulation adds to a roll summary).
    """
    algorithm_for(algorithm, step, tolerance)          # bad options fail here, before the reference runs
    bar = progress(config.stop_time, "reference") if progress else None
    reference = cached_reference(config, cache_dir(), bar)
    if bar is not None:
        bar.close()
    bar = progress(config.stop_time, f"co-simulation ({algorithm})") if progress else None
    try:
        result = run_cosim(config, algorithm, step, tolerance, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    errors = compare(result, reference)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    overlay = plot_overlay(result.series, reference.series, Path(out_dir) / f"roll_cosim_{algorithm}_vs_reference.png",
                           label=f"co-simulation ({algorithm})")
    stats = result.cosim
    keys = {"macro_step_s": stats.macro_step_s, "macro_steps": stats.macro_steps,
            "rejected_steps": stats.rejected_steps, "bonds": to_json(stats.bonds), "vs_reference": errors,
            "reference": {"wall_s": reference.wall_s, "steps": reference.steps, "cached": reference.cached},
            "overlay_png": str(overlay)}
    return result, reference, keys


def _markdown(table1: Table1Result, summary: dict, figures: dict) -> str:
    err = summary["vs_reference"]
    rows = "\n".join(f"| {r.force_N:.2f} | {r.paper_mm:.2f} | {r.model_mm:.4f} | {r.rel_err*100:+.2f} % |"
                     for r in table1.rows[1:])
    bonds = "\n".join(f"| `{b['name']}` | {b['energy_J']:.6f} | {b['residual_J']:.3e} |" for b in summary["bonds"])
    figs = "\n\n".join(f"![{name}]({Path(path).name})" for name, path in figures.items() if str(path).endswith("png"))
    return f"""# softroll demo report

## Case 1: Table I

| force [N] | paper [mm] | model [mm] | rel. error |
|---:|---:|---:|---:|
{rows}

Max |error| {table1.max_rel_err*100:.2f} %, RMS {table1.rms_rel_err*100:.2f} %, exponent n = {table1.exponent:.3f}
(F ∝ δ^n).

## Case 2: co-simulation of the three FMUs against the monolithic reference

Algorithm `{summary['algorithm']}`, macro step {summary['macro_step_s']*1e3:.3f} ms, {summary['macro_steps']} macro steps
({summary['rejected_steps']} rejected), {summary['duration_s']:g} s simulated in {summary['wall_s']:.2f} s wall
(the reference: {summary['reference']['wall_s']:.2f} s, {summary['reference']['steps']} steps).

| measure | value |
|---|---:|
| x_rel = max abs(x − x_ref) / X_T | {err['x_rel']*100:.3f} % |
| sinkage_rel = max abs(s − s_ref) / mean(s_ref) | {err['sinkage_rel']*100:.3f} % |
| theta_rel | {err['theta_rel']*100:.3f} % |
| Lz_rel | {err['Lz_rel']*100:.3f} % |
| px_rel | {err['px_rel']*100:.3f} % |
| contact_force_rel (Fig. 7 snapshots) | {err['contact_force_rel']*100:.3f} % |

Final x = {summary['final']['x_m']:.6f} m, theta = {summary['final']['theta_rad']:.4f} rad, sinkage =
{summary['final']['sinkage_mm']:.4f} mm; largest tracking error {summary['controller']['max_tracking_error_m']*1e3:.3f} mm.

| power bond | energy transferred [J] | accumulated residual [J] |
|---|---:|---:|
{bonds}

## Figures

{figs}
"""


def run_demo(out_dir: Path, progress: Optional[ProgressFactory] = None, algorithm: str = DEFAULT_ALGORITHM,
             step: Optional[float] = None, log: Callable[[str], None] = print) -> dict:
    """The main job: build the FMUs if stale, Table I, Case 2 co-simulated against the reference, report."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    ensure_fmus(log=log)
    table1 = run_table1()
    figures = {"fig5": plot_fig5(table1, out_dir / "fig5_force_deformation.png")}
    (out_dir / "table1.json").write_text(json.dumps(to_json(table1), indent=2) + "\n")
    log(format_table1(table1))
    config = RollConfig()
    result, reference, keys = run_cosim_against_reference(config, algorithm, step, None, out_dir, progress)
    keys["algorithm"] = algorithm
    paths = write_roll_outputs(result, out_dir, prefix="roll_cosim")
    ref_paths = write_roll_outputs(reference, out_dir, prefix="roll_reference", animate=False)
    figures.update({"overlay": keys["overlay_png"], "fig6": paths["fig6"], "fig7": paths["fig7"],
                    "gif": paths.get("gif"), "fig7_reference": ref_paths["fig7"]})
    summary = roll_summary(result, str(paths["csv"]))
    summary.update(keys)
    summary["demo_wall_s"] = time.perf_counter() - start
    (out_dir / "summary.json").write_text(json.dumps(to_json({"table1": table1, "case2": summary}), indent=2) + "\n")
    (out_dir / "README.md").write_text(_markdown(table1, summary, figures))
    return {"table1": to_json(table1), "case2": summary, "report": str(out_dir / "README.md")}
