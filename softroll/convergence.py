"""Convergence of the Case 2 co-simulation to the monolithic reference as the macro step shrinks.

``convergence_study(config, algorithms, steps)`` co-simulates Case 2 with each algorithm at each macro step
(for ``energy``: at each nominal step H with the tolerance :func:`softroll.run_cosim.energy_tolerance` of H,
so that its steps halve with H), compares every run with the reference (:func:`softroll.compare.compare`) and fits
the observed order p of ``x_rel ~ h^p`` in the mean macro step h by least squares in log-log.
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

from cosim import ALGORITHMS

from .cache import cached_reference
from .compare import ERROR_KEYS, compare
from .output import to_json
from .run_cosim import energy_tolerance, run_cosim
from .run_reference import run_reference
from .scenarios import CONVERGENCE_STEPS as DEFAULT_STEPS
from .scenarios import CONVERGENCE_STOP_TIME as STUDY_STOP_TIME
from .scenarios import RollConfig

__all__ = ["ALGORITHM_NAMES", "DEFAULT_STEPS", "STUDY_STOP_TIME", "convergence_study", "markdown_table",
           "missing_orders", "observed_order", "write_report"]

ALGORITHM_NAMES = tuple(ALGORITHMS)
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
    return {**row, "macro_step_s": result.cosim.macro_step_s, "macro_steps": result.cosim.macro_steps,
            "rejected_steps": result.cosim.rejected_steps, "wall_s": result.wall_s, **errors, "failed": None,
            "unstable": _unstable(errors)}


def _unstable(errors: dict) -> bool:
    """A run that left the physics: sinkage or L_z off by more than 100 % (the disc bounced or slid)."""
    return not (errors["sinkage_rel"] <= 1.0 and errors["Lz_rel"] <= 1.0)


def convergence_study(config: RollConfig = RollConfig(stop_time=STUDY_STOP_TIME),
                      algorithms: Sequence[str] = ALGORITHM_NAMES, steps: Sequence[float] = DEFAULT_STEPS,
                      tolerances: Sequence[float] | None = None,
                      cache_dir: str | Path | None = None, fmu_dir: Path | None = None, log: Log = None) -> dict:
    """Errors against the reference for each algorithm as the macro step halves.

    Parameters
    ----------
    config : RollConfig — the case (default: Case 2 shortened to 1.2 s); its ``step`` is the reference's
    algorithms : names from ALGORITHM_NAMES, each run at every one of ``steps``
    steps : macro steps [s] (>= 2; the nominal steps of ``energy``)
    tolerances : the energy algorithm's tolerance at each of ``steps`` (default: energy_tolerance(step))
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
    if len(steps) < 2:
        raise ValueError(f"steps needs >= 2 values, got {len(steps)}")
    if tolerances is not None and "energy" not in algorithms:
        raise ValueError("tolerances apply to the energy algorithm only, which is not among the algorithms")
    tolerances = tuple(energy_tolerance(s) for s in steps) if tolerances is None else tuple(tolerances)
    if len(tolerances) != len(steps):
        raise ValueError(f"tolerances needs one value per step ({len(steps)}), got {len(tolerances)}")
    if any(not s > 0 for s in steps) or any(not t > 0 for t in tolerances):
        raise ValueError(f"steps [s] and tolerances must be > 0, got {tuple(steps)} and {tolerances}")
    unknown = [a for a in algorithms if a not in ALGORITHM_NAMES]
    if unknown:
        raise ValueError(f"algorithms must be among {', '.join(ALGORITHM_NAMES)}, got {', '.join(unknown)}")
    start = time.perf_counter()
    reference = cached_reference(config, cache_dir) if cache_dir is not None else run_reference(config)
    runs = []
    for algorithm in algorithms:
        grid = list(zip(steps, tolerances)) if algorithm == "energy" else [(s, None) for s in steps]
        for step, tolerance in grid:
            row = _run(config, algorithm, step, tolerance, reference, fmu_dir)
            runs.append(row)
            if log:
                knob = f"h {step * 1e3:.3g} ms" + (f", tol {tolerance:.2g}" if tolerance is not None else "")
                log(f"{algorithm:13s} {knob:22s} mean h {row['macro_step_s'] * 1e3:7.4f} ms  x_rel "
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
    lines = ["| algorithm | macro step (, tolerance) | mean macro step [ms] | macro steps | x_rel [%] | "
             "sinkage_rel [%] | theta_rel [%] | Lz_rel [%] | px_rel [%] | contact_force_rel [%] | wall [s] |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in study["runs"]:
        knob = f"{r['step_s'] * 1e3:g} ms" + (f", tol {r['tolerance']:.2g}" if r["tolerance"] is not None else "")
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


def write_report(study: dict, out_dir: str | Path) -> dict[str, Path]:
    """``convergence.png``, ``convergence.md`` and ``convergence.json`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    from .figures import plot_convergence

    paths = {"png": plot_convergence(study, out_dir / "convergence.png"), "md": out_dir / "convergence.md",
             "json": out_dir / "convergence.json"}
    paths["md"].write_text("# Case 2 co-simulation: convergence to the reference\n\n" + markdown_table(study))
    paths["json"].write_text(json.dumps(to_json(study), indent=2, default=float) + "\n")
    return paths


def missing_orders(study: dict) -> list[str]:
    """The algorithms of ``study`` with no observed order (fewer than two stable runs to fit)."""
    return [a for a, p in study["order"].items() if not np.isfinite(p)]
