"""Benchmark: the monolithic reference on Case 2 against scipy's solve_ivp on the same model.

Prints (1) the wall time of ``run_reference`` on the default Case 2 (2 s simulated at RollConfig's default
step; target <= 2 s) and (2) how many times faster it is than scipy's BDF on the ODE of ``ivp_model`` at the
same accuracy (target >= 10). Accuracy: the largest deviation of x(t) and of the sinkage from a converged
reference (the monolithic reference at a quarter of its step), at every step of the reference. solve_ivp's
rtol is the loosest of a sweep whose errors in x and in sinkage are both no worse than the reference's.

Two solve_ivp set-ups integrate the same ODE with the same BDF steps and Newton iterates:
  sparse  ``MassMatrixBDF``: scipy's BDF, Newton matrix S - c S J (sparse) for the mass-scaled Jacobian S J;
  dense   plain ``solve_ivp(method="BDF")`` with the analytic Jacobian J, dense because of M^-1 K: a
          2619 x 2619 LU at each step-size change, about 4500 of them over 2 s (most of an hour), so it
          runs on a short window only, against the reference on the same window.
A ``jac_sparsity`` pattern gives no sparsity either: the rows of v' are dense in u and v.

Run from the repository root: ``python benchmarks/bench_reference.py`` (3-5 minutes on 2 cores).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

import numpy as np

from softroll.run_reference import run_reference
from softroll.scenarios import RollConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ivp_model import IvpRollModel, integrate  # noqa: E402  (benchmarks/ is not a package)

RTOLS = (2e-6, 1e-6, 7e-7, 5e-7, 3e-7, 2e-7, 1e-7)      # loosest first (1e-5, 3e-6 miss by 3-7x)


def _errors(t, x, sinkage, converged, window):
    """Max |x - x_conv| [m] and |sinkage - sinkage_conv| [m] on the output grid up to window [s]."""
    tc, xc, sc = converged
    k = int(np.searchsorted(tc, window + 1e-9))
    if len(t) < k or not np.allclose(t[:k], tc[:k], atol=1e-9):
        raise RuntimeError("output grids differ")
    return float(np.abs(x[:k] - xc[:k]).max()), float(np.abs(sinkage[:k] - sc[:k]).max())


def _reference(window: float, step: float, repeats: int, grid: float):
    """Median and min wall [s] of ``repeats`` runs, and the samples (t, x, sinkage) of the last every grid [s]."""
    walls = []
    for _ in range(repeats):
        res = run_reference(RollConfig(step=step, stop_time=window))
        walls.append(res.wall_s)
    stride = int(round(grid / step))
    s = res.series
    return statistics.median(walls), min(walls), (s["t"][::stride], s["x"][::stride], s["sinkage"][::stride])


def _sweep(window, grid, target, converged, rtols, dense=False, log=None):
    """solve_ivp at each rtol, loosest first, until both errors are within target; returns rows, chosen."""
    rows = []
    t_eval = np.linspace(0.0, window, int(round(window / grid)) + 1)
    for rtol in rtols:
        r = integrate(IvpRollModel(), window, rtol, dense=dense, t_eval=t_eval)
        err = _errors(r.t, r.x, r.sinkage, converged, window)
        ok = err[0] <= target[0] and err[1] <= target[1]
        rows.append((rtol, r, err, ok))
        if log:
            log(f"  solve_ivp {'dense' if dense else 'sparse'} rtol {rtol:.0e}: {r.wall_s:.2f} s, "
                f"err x {err[0]:.2e} m, sinkage {err[1]:.2e} m {'(ok)' if ok else '(worse than the reference)'}")
        if ok:
            return rows, rows[-1]
    return rows, None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short-window", type=float, default=0.15, help="window of the dense run [s] (0: skip)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of the reference per timing")
    args = ap.parse_args(argv)
    log = lambda s: print(s, flush=True)  # noqa: E731
    cfg = RollConfig()
    full, h = cfg.stop_time, cfg.step
    log(f"Case 2: disc {cfg.disc.mass:g} kg from static equilibrium at x0 = {cfg.x0:g} m, X_T = {cfg.travel:g} m "
        f"in {cfg.duration:g} s, Kp {cfg.kp:g} N/m, Kd {cfg.kd:g} N s/m; layer nx = {cfg.layer.nx}, "
        f"ny = {cfg.layer.ny}; {full:g} s simulated; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    log(f"converged reference: monolithic BDF2 at h/4 = {h / 4:g} s ...")
    conv_wall, _, converged = _reference(full, h / 4, 1, h)
    log(f"reference: monolithic BDF2 at h = {h:g} s, {args.repeats} runs ...")
    ref_wall, ref_min, ref = _reference(full, h, args.repeats, h)
    ref_err = _errors(*ref, converged, full)
    log("solve_ivp (sparse, MassMatrixBDF) over the full window, rtol sweep:")
    _, chosen = _sweep(full, h, ref_err, converged, RTOLS, log=log)

    table = [("monolithic reference", f"0-{full:g}", f"h = {h:g} s", ref_wall, *ref_err, 1.0),
             ("converged reference", f"0-{full:g}", f"h = {h / 4:g} s", conv_wall, 0.0, 0.0, None)]
    if chosen:
        rtol, r, err, _ = chosen
        table.append(("solve_ivp BDF, sparse S J", f"0-{full:g}", f"rtol = {rtol:.0e}", r.wall_s, *err,
                      r.wall_s / ref_wall))
        stats = f"{r.segments} segments, {r.events} mode switches, {r.nfev} RHS, {r.njev} Jacobians, {r.nlu} LU"
    if args.short_window > 0:
        w = args.short_window
        log(f"short window 0-{w:g} s: reference, then solve_ivp sparse (rtol sweep) and dense at its rtol ...")
        w_wall, _, w_ref = _reference(w, h, args.repeats, h)
        w_err = _errors(*w_ref, converged, w)
        table.append(("monolithic reference", f"0-{w:g}", f"h = {h:g} s", w_wall, *w_err, 1.0))
        _, w_chosen = _sweep(w, h, w_err, converged, RTOLS, log=log)
        if w_chosen:
            rtol, r, err, _ = w_chosen
            table.append(("solve_ivp BDF, sparse S J", f"0-{w:g}", f"rtol = {rtol:.0e}", r.wall_s, *err,
                          r.wall_s / w_wall))
            _, d_chosen = _sweep(w, h, (np.inf, np.inf), converged, (rtol,), dense=True, log=log)
            _, d, d_err, _ = d_chosen
            table.append(("solve_ivp BDF, dense J", f"0-{w:g}", f"rtol = {rtol:.0e}", d.wall_s, *d_err,
                          d.wall_s / w_wall))

    log(f"\nload average now {os.getloadavg()[0]:.1f}: walls on a shared machine vary by up to ~1.5x run to run")
    log(f"{'engine':<27} {'window [s]':>10} {'setting':>16} {'wall [s]':>9} {'err x [m]':>10} "
        f"{'err sinkage [m]':>15} {'ref faster by':>13}")
    for name, win, setting, wall, ex, es, ratio in table:
        rs = "-" if ratio is None else f"{ratio:.1f}x"
        log(f"{name:<27} {win:>10} {setting:>16} {wall:>9.3f} {ex:>10.2e} {es:>15.2e} {rs:>13}")
    log(f"errors: max over the {h:g} s output grid against the converged reference; walls exclude the static "
        f"equilibrium; reference wall = median of {args.repeats} runs (min {ref_min:.3f} s)")
    ok = True
    log(f"(1) reference wall on the default Case 2 (step {h:g} s): {ref_wall:.3f} s (target <= 2 s): "
        f"{'PASS' if ref_wall <= 2.0 else 'FAIL'}")
    ok &= ref_wall <= 2.0
    if chosen:
        ratio = chosen[1].wall_s / ref_wall
        log(f"(2) reference vs solve_ivp at the same accuracy, 0-{full:g} s: {ratio:.1f}x faster (target >= 10): "
            f"{'PASS' if ratio >= 10 else 'FAIL'}  [{stats}]")
        ok &= ratio >= 10
    else:
        log(f"(2) no rtol in {RTOLS} reached the reference's accuracy")
        ok = False
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
