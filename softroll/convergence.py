"""Convergence of the Case 2 co-simulation to the monolithic reference as the macro step shrinks.

``convergence_study(config, algorithms, steps)`` co-simulates Case 2 with each algorithm at each macro step
(for ``energy``: at each nominal step H with the tolerance :func:`softroll.run_cosim.energy_tolerance` of H,
so that its steps halve with H), compares every run with the reference (:func:`softroll.compare.compare`) and fits
the observed order p of ``x_rel ~ h^p`` in the mean macro step h by least squares in log-log (``order``), and
that of every measure (``order_by_measure``: the contact wrench and the nodal normal and tangential forces
among them).
:func:`write_report` draws the log-log PNG and writes the Markdown table.

The default study is shortened to ``stop_time = 1.2 s`` (the move and 0.2 s of rest) to keep it to minutes.
A relative error is None where the reference's scale is at round-off (:func:`softroll.compare.compare`); the
JSON has null for it and for every NaN (a failed run), never NaN or Infinity.
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from softroll.cosim import ALGORITHMS

from .cache import cache_dir, cached_reference
from .compare import ABSOLUTE_KEYS, ERROR_KEYS, compare
from .output import discard, dumps, error_text, write_text
from .run_cosim import energy_tolerance, run_cosim
from .study import Study, case_config, config_case, fmu_dir_for
from .study import run as run_study
from .scenarios import CONVERGENCE_STEPS as DEFAULT_STEPS
from .scenarios import CONVERGENCE_STOP_TIME as STUDY_STOP_TIME
from .scenarios import RollConfig

__all__ = ["ALGORITHM_NAMES", "DEFAULT_STEPS", "STUDY_STOP_TIME", "convergence_study", "markdown_table",
           "missing_orders", "observed_order", "run_line", "write_report"]

ALGORITHM_NAMES = tuple(ALGORITHMS)
Log = Optional[Callable[[str], None]]


def observed_order(steps: Sequence[float], errors: Sequence[float]) -> float:
    """Least-squares slope of log(error) against log(step) over the finite, positive pairs (NaN if < 2)."""
    h, e = np.asarray(steps, float), np.asarray(errors, float)
    ok = np.isfinite(h) & np.isfinite(e) & (h > 0) & (e > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(h[ok]), np.log(e[ok]), 1)[0])


@dataclass(frozen=True)
class ConvergenceRun:
    """The task of one run of the study (:func:`softroll.study.run`): co-simulate the case and compare it
    with the reference, cached in ``reference_cache`` (default the softroll cache), FMUs from ``fmu_dir``."""

    reference_cache: str | None = None
    fmu_dir: str | None = None

    def reference(self, config: RollConfig, progress=None):
        return cached_reference(config, Path(self.reference_cache) if self.reference_cache else cache_dir(),
                                progress)

    def __call__(self, case: dict, fmu_hashes=None, progress=None) -> dict:
        config, options = case_config(case)
        fmu_dir = Path(self.fmu_dir) if self.fmu_dir else fmu_dir_for(fmu_hashes, config.layer.nx)
        row = _run(config, options["algorithm"], options["cosim_step"], options["tolerance"],
                   self.reference(config, progress), fmu_dir, progress)
        return {**case, **row, "error": row["failed"]}


def _run(config: RollConfig, algorithm: str, step: float, tolerance: float | None, reference, fmu_dir,
         progress=None) -> dict:
    row = {"algorithm": algorithm, "step_s": step, "tolerance": tolerance}
    try:
        result = run_cosim(config, algorithm, step, tolerance, fmu_dir=fmu_dir, progress=progress)
    except Exception as exc:                    # a diverging or failing run is a data point, not a crash
        return {**row, "macro_step_s": step, "macro_steps": 0, "rejected_steps": 0, "wall_s": float("nan"),
                **{k: float("nan") for k in ERROR_KEYS + ABSOLUTE_KEYS}, "failed": error_text(exc),
                "unstable": True}
    errors = compare(result, reference, absolute=True)
    if not all(np.isfinite(result.series[c]).all() for c in ("x", "y")):
        errors = {k: float("inf") for k in ERROR_KEYS + ABSOLUTE_KEYS}
    return {**row, "macro_step_s": result.cosim.macro_step_s, "macro_steps": result.cosim.macro_steps,
            "rejected_steps": result.cosim.rejected_steps, "wall_s": result.wall_s, **errors, "failed": None,
            "unstable": _unstable(errors)}


def _value(errors: dict, key: str) -> float:
    """Error ``key`` as a float: NaN where it is None (the reference at rest)."""
    value = errors[key]
    return float("nan") if value is None else float(value)


def _unstable(errors: dict) -> bool:
    """A run that left the physics: sinkage or L_z off by more than 100 % (the disc bounced or slid); a
    measure the reference at rest leaves undefined (None) does not count."""
    return any(errors[k] is not None and not errors[k] <= 1.0 for k in ("sinkage_rel", "Lz_rel"))


def _pct(value, width: int, digits: int) -> str:
    return f"{value * 100:{width}.{digits}f}" if value is not None else f"{'n/a':>{width}}"


#: printed once, with the first failed or unstable run of a study's log
RUN_NOTE = ("note: a failed run (stopped as diverged, or a step an FMU refused) and an unstable one (sinkage or L_z "
            "off the reference by more than 100 %) are data points of the study: each is marked in its row and "
            "left out of the observed order")


def run_line(row: dict) -> str:
    """The log line of one run of the study: its macro step and errors [%], or why it failed."""
    knob = f"h {row['step_s'] * 1e3:.3g} ms" + (f", tol {row['tolerance']:.2g}" if row["tolerance"] else "")
    head = f"{row['algorithm']:13s} {knob:22s}"
    if row["failed"]:
        return f"{head} failed: {row['failed']}"
    return (f"{head} mean h {row['macro_step_s'] * 1e3:7.4f} ms  x_rel "
            f"{_pct(row['x_rel'], 9, 4)} %  sinkage {_pct(row['sinkage_rel'], 8, 4)} %  Lz "
            f"{_pct(row['Lz_rel'], 8, 4)} %  wrench {_pct(row['contact_wrench_rel'], 7, 3)} % (mean "
            f"{_pct(row['contact_wrench_mean_rel'], 7, 4)} %)  Fn "
            f"{_pct(row['normal_force_rel'], 7, 3)} %  Ft {_pct(row['tangential_force_rel'], 7, 3)} %  wall "
            f"{row['wall_s']:6.2f} s" + ("  unstable" if row["unstable"] else ""))


def convergence_study(config: RollConfig = RollConfig(stop_time=STUDY_STOP_TIME),
                      algorithms: Sequence[str] = ALGORITHM_NAMES, steps: Sequence[float] = DEFAULT_STEPS,
                      tolerances: Sequence[float] | None = None,
                      cache_dir: str | Path | None = None, fmu_dir: Path | None = None, log: Log = None,
                      progress: Optional[Callable[[float, float], None]] = None, client=None,
                      runs_progress: Optional[Callable[[int, int, int], None]] = None) -> dict:
    """Errors against the reference for each algorithm as the macro step halves.

    Parameters
    ----------
    config : RollConfig — the case (default: Case 2 shortened to 1.2 s); its ``step`` is the reference's
    algorithms : names from ALGORITHM_NAMES, each run at every one of ``steps``
    steps : macro steps [s] (>= 2; the nominal steps of ``energy``)
    tolerances : the energy algorithm's tolerance at each of ``steps`` (default: energy_tolerance(step))
    cache_dir : where the reference and the runs are cached (None: the softroll cache)
    fmu_dir : the FMU folder (default :func:`softroll.build.default_fmu_dir`)
    log : callable receiving one line per run (:func:`run_line`), and RUN_NOTE once, before the first failed or
        unstable run
    progress : callable(t [s], stop_time [s]) passed to the reference and to every run (in process)
    runs_progress : callable(done, total, failed) [runs], called as the runs are done (cached ones first)
    client : a ``dask.distributed.Client`` to run the study's runs on (None: one after the other here);
        it is a :class:`softroll.study.Study` of the algorithms and steps, run by :func:`softroll.study.run`

    Returns
    -------
    dict: ``config`` (the case's parameters), ``reference`` (wall_s, steps), ``runs`` (one row per run: algorithm,
    step_s, tolerance, macro_step_s (mean), macro_steps, rejected_steps, wall_s, the ERROR_KEYS, failed) and
    ``order`` (algorithm -> observed order of x_rel in the mean macro step, least squares in log-log over the
    stable runs; a run is ``unstable`` where sinkage_rel or Lz_rel exceeds 100 %), ``order_all_runs`` (the
    same fit over every run), ``order_by_measure`` (algorithm -> ERROR_KEYS -> the observed order of that
    measure over the stable runs; NaN, null in the JSON, where fewer than two runs give a positive error).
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
    base = config_case(config)
    cases = [{**base, "engine": "cosim", "algorithm": a, "cosim_step": h, **({"tolerance": tol} if tol else {})}
             for a in algorithms for h, tol in (zip(steps, tolerances) if a == "energy" else ((s, None) for s in steps))]
    task = ConvergenceRun(None if cache_dir is None else str(cache_dir), None if fmu_dir is None else str(fmu_dir))

    noted = False

    def logged(_, row: dict) -> None:
        nonlocal noted
        if log:
            if (row["failed"] or row["unstable"]) and not noted:
                log(RUN_NOTE)
                noted = True
            log(run_line(row))

    reference = task.reference(config, progress)
    table = run_study(Study("convergence", cases=cases), client, cache=None if cache_dir is None else
                      Path(cache_dir) / "convergence", task=task, on_row=logged, run_progress=progress,
                      progress=runs_progress)
    runs = [{k: v for k, v in row.items() if k not in ("error", "host") and k not in base
             and k not in ("engine", "cosim_step")} for row in table.rows]
    def fit(a, rows, key="x_rel"):
        return observed_order([r["macro_step_s"] for r in rows if r["algorithm"] == a],
                              [_value(r, key) for r in rows if r["algorithm"] == a])

    stable = [r for r in runs if not r["unstable"]]
    order = {a: fit(a, stable) for a in algorithms}
    order_all = {a: fit(a, runs) for a in algorithms}
    by_measure = {a: {k: fit(a, stable, k) for k in ERROR_KEYS} for a in algorithms}
    return {"config": json.loads(json.dumps(dataclasses.asdict(config), default=repr)),
            "reference": {"wall_s": reference.wall_s, "steps": reference.steps, "step_s": config.step},
            "runs": runs, "order": order, "order_all_runs": order_all, "order_by_measure": by_measure,
            "wall_s": time.perf_counter() - start}


def markdown_table(study: dict) -> str:
    """The study as a Markdown table (errors in %), with the observed orders below."""
    lines = ["| algorithm | macro step (, tolerance) | mean macro step [ms] | macro steps | "
             + " | ".join(f"{k} [%]" for k in ERROR_KEYS) + " | wall [s] |",
             "|---|---:|---:|---:|" + "---:|" * len(ERROR_KEYS) + "---:|"]
    for r in study["runs"]:
        knob = f"{r['step_s'] * 1e3:g} ms" + (f", tol {r['tolerance']:.2g}" if r["tolerance"] is not None else "")
        errs = " | ".join("—" if r["failed"] else "n/a" if r[k] is None else f"{r[k] * 100:.4f}"
                          if math.isfinite(r[k]) else str(r[k]) for k in ERROR_KEYS)
        note = " failed" if r["failed"] else " unstable" if r["unstable"] else ""
        wall = "—" if r["failed"] or r["wall_s"] is None or not math.isfinite(r["wall_s"]) else f"{r['wall_s']:.2f}"
        lines.append(f"| {r['algorithm']}{note} | {knob} | {r['macro_step_s'] * 1e3:.4f} | {r['macro_steps']} | "
                     f"{errs} | {wall} |")
    failed = [r for r in study["runs"] if r["failed"]]
    if failed or any(r["unstable"] for r in study["runs"]):
        lines += ["", "*failed*: the run stopped (it diverged, or an FMU refused a step) and has no errors (—); "
                  "*unstable*: sinkage or L_z off the reference by more than 100 %. Neither counts in the observed "
                  "orders."]
        lines += [f"- {r['algorithm']}, {r['step_s'] * 1e3:g} ms: {r['failed']}" for r in failed]
    lines.append("")
    lines.append("Observed order of x_rel in the (mean) macro step, least squares in log-log over the stable runs: "
                 + ", ".join(f"{a} {_order_text(p)}" for a, p in study["order"].items()) + " (over every run: "
                 + ", ".join(f"{a} {_order_text(p)}" for a, p in study["order_all_runs"].items())
                 + "; n/a: fewer than two runs to fit).")
    lines.append(f"Reference: monolithic BDF2, step {study['reference']['step_s'] * 1e3:g} ms; "
                 f"stop time {study['config']['stop_time']:g} s.")
    by_measure = study.get("order_by_measure")
    if by_measure:
        lines += ["", "Observed order of each measure in the (mean) macro step, least squares in log-log over the "
                  "stable runs (n/a: fewer than two runs with a positive error):", "",
                  "| algorithm | " + " | ".join(ERROR_KEYS) + " |", "|---|" + "---:|" * len(ERROR_KEYS)]
        lines += [f"| {a} | " + " | ".join(_order_text(orders.get(k)) for k in ERROR_KEYS) + " |"
                  for a, orders in by_measure.items()]
    return "\n".join(lines) + "\n"


def _order_text(p) -> str:
    return "n/a" if p is None or not math.isfinite(p) else f"{p:.2f}"


def write_report(study: dict, out_dir: str | Path) -> dict[str, Path]:
    """``convergence.png``, ``convergence.md`` and ``convergence.json`` into ``out_dir``: the old table and JSON
    are removed first and written last, each file through a temporary one."""
    from .figures import plot_convergence

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"png": out_dir / "convergence.png", "md": out_dir / "convergence.md", "json": out_dir / "convergence.json"}
    discard(paths["md"], paths["json"])
    plot_convergence(study, paths["png"])
    write_text(paths["md"], "# Case 2 co-simulation: convergence to the reference\n\n" + markdown_table(study))
    write_text(paths["json"], dumps(study) + "\n")
    return paths


def missing_orders(study: dict) -> list[str]:
    """The algorithms of ``study`` with no observed order (fewer than two stable runs to fit)."""
    return [a for a, p in study["order"].items() if p is None or not math.isfinite(p)]
