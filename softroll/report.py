"""The co-simulation runs of the CLI: Case 2 against the cached reference, and the demo's report folder.

The demo's summary (``summary.json`` and ``README.md``) is removed first and written last, every file
through a temporary one: an interrupted demo never leaves a folder whose summary claims files it did not
write.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Optional

from .build import ensure_fmus
from .cache import cache_dir, cached_reference
from .compare import compare, format_error
from .figures import plot_fig5, plot_nodal_forces, plot_overlay
from .output import WEIGHTS, Tally, discard, dumps, roll_outputs_weight, roll_summary, to_json, write_roll_outputs, \
    write_text
from .results import Table1Result
from .run_cosim import algorithm_for, run_cosim
from .scenarios import DEFAULT_ALGORITHM, RollConfig
from .table1 import format_table1, run_table1

__all__ = ["COMPARISON_WEIGHT", "run_cosim_against_reference", "run_demo"]

ProgressFactory = Callable[[float, str], Callable]
#: told of the files as they are written: ``files(done, total, label)`` [steps of :class:`softroll.output.Tally`]
FilesProgress = Optional[Callable[[float, float, str], None]]
#: the steps of the two figures of :func:`run_cosim_against_reference`
COMPARISON_WEIGHT = WEIGHTS["overlay"] + WEIGHTS["nodal_forces"]


def run_cosim_against_reference(config: RollConfig, algorithm: str, step: float, tolerance: Optional[float],
                                out_dir: Path, progress: Optional[ProgressFactory] = None, stale=(),
                                tally: Tally | None = None) -> tuple:
    """Co-simulate Case 2, compare it with the (cached) reference and plot the overlay and the nodal forces at
    the snapshot times after the start (:func:`softroll.figures.plot_nodal_forces`, where there are any), each
    counted on ``tally`` (COMPARISON_WEIGHT steps); the files ``stale`` (a summary that is written last) are
    removed before the overlay is written.

    Returns (cosim RollResult, reference RollResult, the JSON keys the co-simulation adds to a roll summary).
    """
    algorithm_for(algorithm, step, tolerance, config)  # bad options and step counts fail here, before the reference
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
    errors = compare(result, reference, absolute=True)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    discard(*stale)
    tally = tally or Tally(COMPARISON_WEIGHT)
    label = f"co-simulation ({algorithm})"
    overlay = tally.write("overlay", Path(out_dir) / f"roll_cosim_{algorithm}_vs_reference.png",
                          lambda path: plot_overlay(result.series, reference.series, path, label=label))
    nodal = None
    if any(s.t > 0 for s in result.snapshots):
        nodal = tally.write("nodal_forces", Path(out_dir) / f"roll_cosim_{algorithm}_nodal_forces_vs_reference.png",
                            lambda path: plot_nodal_forces(result, reference, path, label=label))
    else:
        tally.add(WEIGHTS["nodal_forces"])
    stats = result.cosim
    keys = {"macro_step_s": stats.macro_step_s, "macro_steps": stats.macro_steps,
            "rejected_steps": stats.rejected_steps, "bonds": to_json(stats.bonds), "vs_reference": errors,
            "reference": {"wall_s": reference.wall_s, "steps": reference.steps, "cached": reference.cached},
            "overlay_png": str(overlay), "nodal_forces_png": None if nodal is None else str(nodal)}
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
| x_rel = max abs(x − x_ref) / X_T | {format_error(err, 'x_rel')} |
| sinkage_rel = max abs(s − s_ref) / mean(s_ref) | {format_error(err, 'sinkage_rel')} |
| theta_rel | {format_error(err, 'theta_rel')} |
| Lz_rel | {format_error(err, 'Lz_rel')} |
| px_rel | {format_error(err, 'px_rel')} |
| contact_wrench_rel = max(abs(ΔF_x), abs(ΔF_y), abs(Δτ)/R) / (m g), largest over the run | {format_error(err, 'contact_wrench_rel')} |
| contact_wrench_mean_rel = the same, time mean over the run | {format_error(err, 'contact_wrench_mean_rel')} |
| normal_force_rel = max_i abs(ΔF_N,i) / max_i F_N,ref,i (Fig. 7 times) | {format_error(err, 'normal_force_rel')} |
| tangential_force_rel = max_i abs(ΔF_t,i) / max_i F_N,ref,i (Fig. 7 times) | {format_error(err, 'tangential_force_rel')} |

Final x = {summary['final']['x_m']:.6f} m, theta = {summary['final']['theta_rad']:.4f} rad, sinkage =
{summary['final']['sinkage_mm']:.4f} mm; largest tracking error {summary['controller']['max_tracking_error_m']*1e3:.3f} mm.

| power bond | energy transferred [J] | accumulated residual [J] |
|---|---:|---:|
{bonds}

## Figures

{figs}
"""


def run_demo(out_dir: Path, progress: Optional[ProgressFactory] = None, algorithm: str = DEFAULT_ALGORITHM,
             step: Optional[float] = None, log: Callable[[str], None] = print, files: FilesProgress = None) -> dict:
    """The main job: build the FMUs if stale, Table I, Case 2 co-simulated against the reference, report.
    ``progress`` makes the runs' bars; ``files(done, total, label)`` is told of the files written after them
    (the comparison, the two runs' outputs and the summary)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    discard(out_dir / "summary.json", out_dir / "README.md")       # written last, when all else is there
    start = time.perf_counter()
    ensure_fmus(log=log)
    table1 = run_table1()
    figures = {"fig5": plot_fig5(table1, out_dir / "fig5_force_deformation.png")}
    write_text(out_dir / "table1.json", dumps(table1) + "\n")
    log(format_table1(table1))
    config = RollConfig()
    tally = Tally(COMPARISON_WEIGHT + roll_outputs_weight(config) + roll_outputs_weight(config, animate=False)
                  + 2 * WEIGHTS["text"], files)
    result, reference, keys = run_cosim_against_reference(config, algorithm, step, None, out_dir, progress,
                                                          tally=tally)
    keys["algorithm"] = algorithm
    paths = write_roll_outputs(result, out_dir, prefix="roll_cosim", tally=tally)
    ref_paths = write_roll_outputs(reference, out_dir, prefix="roll_reference", animate=False, tally=tally)
    figures.update({"overlay": keys["overlay_png"], "nodal_forces": keys["nodal_forces_png"], "fig6": paths["fig6"],
                    "fig7": paths["fig7"],
                    "gif": paths.get("gif"), "fig7_reference": ref_paths["fig7"]})
    summary = roll_summary(result, str(paths["csv"]))
    summary.update(keys)
    summary["demo_wall_s"] = time.perf_counter() - start
    tally.write("text", out_dir / "summary.json",
                lambda path: write_text(path, dumps({"table1": table1, "case2": summary}) + "\n"))
    tally.write("text", out_dir / "README.md", lambda path: write_text(path, _markdown(table1, summary, figures)))
    return {"table1": to_json(table1), "case2": summary, "report": str(out_dir / "README.md")}
