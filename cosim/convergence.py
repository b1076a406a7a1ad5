"""Convergence of the Case 2 co-simulation to the monolithic reference as the macro step shrinks.

``convergence_study(config, algorithms, steps)`` co-simulates Case 2 with each algorithm at each macro step
(for ``energy``: at each tolerance, plotted at its mean macro step), compares every run with the reference
(:func:`cosim.compare.compare`) and fits the observed order p of ``x_rel ~ h^p`` by least squares in log-log.
:func:`write_report` draws the log-log PNG and writes the Markdown table.

The default study is shortened to ``stop_time = 1.2 s`` (the move and 0.2 s of rest) to keep it to minutes.
"""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from .compare import ERROR_KEYS, cached_reference, compare
from .cosim_roll import run_cosim
from .roll import run_reference
from .scenarios import RollConfig

__all__ = ["DEFAULT_STEPS", "DEFAULT_TOLERANCES", "STUDY_STOP_TIME", "convergence_study", "observed_order",
           "run_convergence_cli", "write_report"]

STUDY_STOP_TIME = 1.2                                     # [s]
DEFAULT_STEPS = (4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4)           # [s], halving
DEFAULT_TOLERANCES = (1e-4, 3e-5, 1e-5, 3e-6, 1e-6)        # energy: abs [J] and rel tolerance
Log = Optional[Callable[[str], None]]


def observed_order(steps: Sequence[float], errors: Sequence[float]) -> float:
    """Least-squares slope of log(error) against log(step) over the finite, positive pairs (NaN if < 2)."""
    h, e = np.asarray(steps, float), np.asarray(errors, float)
    ok = np.isfinite(h) & np.isfinite(e) & (h > 0) & (e > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(h[ok]), np.log(e[ok]), 1)[0])


def _run(config: RollConfig, algorithm: str, step: float, tolerance: float | None, reference, fmu_dir) -> dict:
    row = {"algorithm": algorithm, "step_s": step, "tolerance": tolerance}
    try:
        result = run_cosim(config, algorithm, step, tolerance, fmu_dir=fmu_dir)
    except Exception as exc:                    # a diverging or failing run is a data point, not a crash
        return {**row, "macro_step_s": step, "macro_steps": 0, "rejected_steps": 0, "wall_s": float("nan"),
                **{k: float("nan") for k in ERROR_KEYS}, "failed": f"{type(exc).__name__}: {exc}", "unstable": True}
    errors = compare(result, reference)
    if not all(np.isfinite(result.series[c]).all() for c in ("x", "y")):
        errors = {k: float("inf") for k in ERROR_KEYS}
    return {**row, "macro_step_s": result.extra["macro_step_s"], "macro_steps": result.extra["macro_steps"],
            "rejected_steps": result.extra["rejected_steps"], "wall_s": result.wall_s, **errors, "failed": None,
            "unstable": _unstable(errors)}


def _unstable(errors: dict) -> bool:
    """A run that left the physics: sinkage or L_z off by more than 100 % (the disc bounced or slid)."""
    return not (errors["sinkage_rel"] <= 1.0 and errors["Lz_rel"] <= 1.0)


def convergence_study(config: RollConfig = RollConfig(stop_time=STUDY_STOP_TIME),
                      algorithms: Sequence[str] = ("jacobi", "gauss-seidel", "energy"),
                      steps: Sequence[float] = DEFAULT_STEPS, tolerances: Sequence[float] = DEFAULT_TOLERANCES,
                      cache_dir: str | Path | None = None, fmu_dir: Path | None = None, log: Log = None) -> dict:
    """Errors against the reference for each algorithm as the macro step halves.

    Parameters
    ----------
    config : RollConfig — the case (default: Case 2 shortened to 1.2 s); its ``step`` is the reference's
    algorithms : names (``jacobi``, ``gauss-seidel``, ``iterative`` at each of ``steps``; ``energy`` at each of
        ``tolerances``, with initial step 1e-3 s)
    steps : macro steps [s] (>= 2); tolerances : energy tolerances (>= 2)
    cache_dir : where the reference is cached (None: not cached); fmu_dir : the FMU folder (default dist/fmu)
    log : callable receiving one line per run

    Returns
    -------
    dict: ``config`` (the case's parameters), ``reference`` (wall_s, steps), ``runs`` (one row per run: algorithm,
    step_s, tolerance, macro_step_s (mean), macro_steps, rejected_steps, wall_s, the ERROR_KEYS, failed) and
    ``order`` (algorithm -> observed order of x_rel in the mean macro step, least squares in log-log over the
    stable runs; a run is ``unstable`` where sinkage_rel or Lz_rel exceeds 100 %), ``order_all_runs`` (the
    same fit over every run).
    """
    if len(steps) < 2 or len(tolerances) < 2:
        raise ValueError(f"steps and tolerances need >= 2 values each, got {len(steps)} and {len(tolerances)}")
    if any(not s > 0 for s in steps) or any(not t > 0 for t in tolerances):
        raise ValueError("steps [s] and tolerances must be > 0")
    start = time.perf_counter()
    reference = cached_reference(config, cache_dir) if cache_dir is not None else run_reference(config)
    runs = []
    for algorithm in algorithms:
        grid = [(1e-3, t) for t in tolerances] if algorithm == "energy" else [(s, None) for s in steps]
        for step, tolerance in grid:
            row = _run(config, algorithm, step, tolerance, reference, fmu_dir)
            runs.append(row)
            if log:
                knob = f"tol {tolerance:.0e}" if tolerance is not None else f"h {step * 1e3:.3g} ms"
                log(f"{algorithm:13s} {knob:12s} mean h {row['macro_step_s'] * 1e3:7.4f} ms  x_rel "
                    f"{row['x_rel'] * 100:9.4f} %  sinkage {row['sinkage_rel'] * 100:8.4f} %  Lz "
                    f"{row['Lz_rel'] * 100:8.4f} %  Fn {row['contact_force_rel'] * 100:7.3f} %  wall "
                    f"{row['wall_s']:6.2f} s" + (f"  FAILED {row['failed']}" if row["failed"] else ""))
    def fit(a, rows):
        return observed_order([r["macro_step_s"] for r in rows if r["algorithm"] == a],
                              [r["x_rel"] for r in rows if r["algorithm"] == a])

    stable = [r for r in runs if not r["unstable"]]
    order = {a: fit(a, stable) for a in algorithms}
    order_all = {a: fit(a, runs) for a in algorithms}
    return {"config": json.loads(json.dumps(dataclasses.asdict(config), default=repr)),
            "reference": {"wall_s": reference.wall_s, "steps": reference.steps, "step_s": config.step},
            "runs": runs, "order": order, "order_all_runs": order_all, "wall_s": time.perf_counter() - start}


def markdown_table(study: dict) -> str:
    """The study as a Markdown table (errors in %), with the observed orders below."""
    lines = ["| algorithm | macro step / tolerance | mean macro step [ms] | macro steps | x_rel [%] | "
             "sinkage_rel [%] | theta_rel [%] | Lz_rel [%] | px_rel [%] | contact_force_rel [%] | wall [s] |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in study["runs"]:
        knob = f"tol {r['tolerance']:.0e}" if r["tolerance"] is not None else f"{r['step_s'] * 1e3:g} ms"
        errs = " | ".join(f"{r[k] * 100:.4f}" if np.isfinite(r[k]) else str(r[k]) for k in ERROR_KEYS)
        note = " failed" if r["failed"] else " unstable" if r["unstable"] else ""
        lines.append(f"| {r['algorithm']}{note} | {knob} | {r['macro_step_s'] * 1e3:.4f} | {r['macro_steps']} | "
                     f"{errs} | {r['wall_s']:.2f} |")
    lines.append("")
    lines.append("Observed order of x_rel in the (mean) macro step, least squares in log-log over the stable runs: "
                 + ", ".join(f"{a} {p:.2f}" for a, p in study["order"].items()) + " (over every run: "
                 + ", ".join(f"{a} {p:.2f}" for a, p in study["order_all_runs"].items()) + ").")
    lines.append(f"Reference: monolithic BDF2, step {study['reference']['step_s'] * 1e3:g} ms; "
                 f"stop time {study['config']['stop_time']:g} s.")
    return "\n".join(lines) + "\n"


def plot_study(study: dict, path: Path) -> Path:
    """Log-log x_rel (and sinkage_rel, dashed) against the mean macro step, one colour per algorithm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for k, algorithm in enumerate(dict.fromkeys(r["algorithm"] for r in study["runs"])):
        rows = sorted((r for r in study["runs"] if r["algorithm"] == algorithm), key=lambda r: r["macro_step_s"])
        h = np.array([r["macro_step_s"] for r in rows])
        colour = f"C{k}"
        bad = np.array([r["unstable"] for r in rows], bool)
        for key, style, label in (("x_rel", "o-", "x"), ("sinkage_rel", "s--", "sinkage")):
            e = np.array([r[key] for r in rows], float)
            ok = np.isfinite(e) & (e > 0)
            extra = f" (order {study['order'][algorithm]:.2f})" if key == "x_rel" else ""
            ax.loglog(h[ok & ~bad] * 1e3, e[ok & ~bad] * 100, style, color=colour, label=f"{algorithm}: {label}{extra}")
            if np.any(ok & bad):
                ax.loglog(h[ok & bad] * 1e3, e[ok & bad] * 100, "x", color=colour, markersize=8)
    ax.set_xlabel("mean macro step [ms]")
    ax.set_ylabel("error against the reference [%]")
    ax.set_title(f"Case 2 co-simulation, {study['config']['stop_time']:g} s (x: unstable run)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_report(study: dict, out_dir: str | Path) -> dict[str, Path]:
    """``convergence.png``, ``convergence.md`` and ``convergence.json`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"png": plot_study(study, out_dir / "convergence.png"), "md": out_dir / "convergence.md",
             "json": out_dir / "convergence.json"}
    paths["md"].write_text("# Case 2 co-simulation: convergence to the reference\n\n" + markdown_table(study))
    paths["json"].write_text(json.dumps(study, indent=2, default=float) + "\n")
    return paths


def run_convergence_cli(args) -> int:
    """``softroll convergence``: options read from ``args`` when present (``algorithms``, ``steps``,
    ``tolerances``, ``stop_time``, ``out``, ``json``); exit 0, or 1 when a run failed."""
    from .report import cache_dir

    algorithms = getattr(args, "algorithms", None) or ("jacobi", "gauss-seidel", "energy")
    if isinstance(algorithms, str):
        algorithms = tuple(a.strip() for a in algorithms.split(",") if a.strip())
    steps = getattr(args, "steps", None) or DEFAULT_STEPS
    tolerances = getattr(args, "tolerances", None) or DEFAULT_TOLERANCES
    stop = getattr(args, "stop_time", None) or STUDY_STOP_TIME
    quiet = getattr(args, "json", None) == "-"
    study = convergence_study(RollConfig(stop_time=stop), algorithms, steps, tolerances, cache_dir(),
                              log=None if quiet else print)
    paths = write_report(study, getattr(args, "out", None) or "out")
    if not quiet:
        print(markdown_table(study))
        print(f"figure: {paths['png']}\ntable: {paths['md']}")
    if getattr(args, "json", None):
        from .output import write_json
        write_json(study, args.json)
    return 1 if any(r["failed"] for r in study["runs"]) else 0
