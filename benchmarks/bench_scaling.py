"""Benchmark: the cost of a layer step against the mesh, and the mesh refinement study of the model.

(1) Scaling. For nx = 200, 400, 800, 1600 and 3200 (ny = 3): milliseconds per step and peak memory of
  reference  the monolithic reference (``softroll.monolithic.MonolithicReference``), Case 2 from the static
             equilibrium at x0, ``--steps`` steps of 1.25 ms (default 240: the first 0.3 s, the acceleration);
  stepper    what the SoftLayer FMU wraps: ``softlayer.dynamics.LayerStepper.step``, one 1.25 ms step per call,
             driven by a prescribed rolling motion (the disc at its static height, x(t) of Case 2's trajectory,
             theta = -(x - x0) / (R - sinkage)), the same number of steps;
  fmu        the SoftLayer FMU itself, built for each nx (``layer.nx`` is structural: ``softroll.build.build_all``
             with that case's start values, into a temporary folder, before the runs) and driven through the
             master's FMU wrapper (``cosim.fmu.FmuInstance``) by the same motion: per macro step the six disc
             inputs set, fmi2DoStep, the wrench and the observables read, as the master does. Its solver
             statistics are the FMU's own: not shown.
  Each (engine, nx) runs in a fresh process, ``--repeats`` times (default 3) in turn with the others, so that a slow
  spell of a shared machine falls on every mesh; the table shows the fastest run (a shared machine only ever adds
  time), with the spread of all, and the ratio is also printed between the median runs. A process's peak
  resident memory (interpreter and libraries included:
  the 'base' column is that process before it builds the layer) is the memory figure. BLAS runs
  single-threaded (OPENBLAS_NUM_THREADS=1 and the like, unless --blas-threads says otherwise): the dense
  solves are small, and a shared machine makes multithreaded OpenBLAS erratic. Also printed: contact nodes
  and candidates at the end, active-set rounds per step (mean, max) and compliance columns solved.
  Targets: ms/step at nx = 3200 <= 20x that at nx = 200 (same run), peak memory at nx = 3200 < 500 MB.

(2) Refinement (``--refine``, default on): nx = 200 -> 3200 with the default per-area contact law: Table I's
  49.05 N row (deformation, contact nodes, contact width), the penalty penetration at 98.1 N, and Case 2 with
  the reference (2 s): the sinkage at t = 0.5 s (top speed) and its mean over the run, the contact width
  averaged over the move (0 < t <= 1 s, the span between the outermost contact nodes, which moves in steps of
  one element), and the final x. Each column is followed by its successive differences and the observed order
  p = log2(|d_i| / |d_{i+1}|) of the last three meshes, with a least-squares slope over all of them.

Run from the repository root: ``python benchmarks/bench_scaling.py`` (about 2.5 minutes on 2 cores: the five
FMU builds, the scaling's three rounds, then the refinement's five runs of Case 2). ``--no-refine`` skips part (2),
``--no-scaling`` part (1).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

NX = (200, 400, 800, 1600, 3200)
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _rss_mb() -> float:
    """This process's peak resident memory [MB]: Linux's VmHWM, which starts afresh at exec (ru_maxrss does not: a
    child started from a large parent reports at least the parent's size), else ru_maxrss."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0                       # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0        # KiB on Linux


def _case(nx: int, stop_time: float = 2.0):
    from softroll.scenarios import RollConfig
    config = RollConfig(stop_time=stop_time, snapshot_times=())
    return replace(config, layer=replace(config.layer, nx=nx))


def _solver_stats(integrator, rounds, passes, candidates):
    surface = integrator.last_surface
    rounds.append(surface.solution.rounds)
    passes.append(surface.passes)
    candidates.append(len(surface.candidates))


def _rolling(config, pose0):
    """The prescribed motion of the stepper and fmu engines: the pose (x [m], y [m], theta [rad]) at t [s], the disc
    at its static height ``pose0[1]`` along Case 2's x(t), rolling without slip on the sunk radius."""
    import numpy as np
    traj = config.trajectory()
    rolling_radius = config.disc.radius - (config.layer.thickness + config.disc.radius - pose0[1])

    def pose(t: float):
        x = float(traj.position(t))
        return np.array([x, pose0[1], -(x - config.x0) / rolling_radius])
    return pose


def _fmu_worker(config, fmu_dir: Path, steps: int) -> dict:
    """The fmu engine's run: set-up time, the wall of each macro step [s] and the contact nodes at the end."""
    import numpy as np
    from softroll.cosim.fmu import FmuInstance
    start = time.perf_counter()
    layer = FmuInstance(fmu_dir / "SoftLayer.fmu", "softlayer")
    try:
        layer.setup_experiment(0.0)
        layer.enter_initialization_mode()
        layer.exit_initialization_mode()
        inputs = layer.real_refs(["contact.x", "contact.y", "contact.theta", "contact.v_x", "contact.v_y",
                                  "contact.omega"])
        outputs = layer.real_refs(["contact.F_x", "contact.F_y", "contact.tau", "contact_width", "max_deformation",
                                   "elastic_energy", "dissipated_energy"])
        count = layer.refs(["contact_node_count"], "Integer")
        pose = _rolling(config, layer.get(inputs)[:3].copy())    # the start values: the static equilibrium pose
        setup = time.perf_counter() - start
        h, walls = config.step, []
        for k in range(steps):
            p0, p1 = pose(k * h), pose((k + 1) * h)
            t0 = time.perf_counter()
            layer.set_real(inputs, np.concatenate([p0, (p1 - p0) / h]))
            layer.do_step(k * h, h)
            layer.get(outputs)
            layer.get(count)
            walls.append(time.perf_counter() - t0)
        contact_nodes = int(layer.get(count)[0])
        layer.terminate()
    finally:
        layer.close()
    return {"setup_s": setup, "walls": walls, "contact_nodes": contact_nodes}


def run_worker(engine: str, nx: int, steps: int, fmu_dir: Path | None = None) -> dict:
    """One (engine, nx): set-up time, ms/step, solver statistics (None for the fmu engine) and the peak memory of
    this process; the fmu engine runs the SoftLayer FMU in ``fmu_dir``, built for this nx."""
    import numpy as np
    from softroll.softlayer.dynamics import LayerStepper
    from softroll.monolithic import MonolithicReference
    base = _rss_mb()
    config = _case(nx)
    h = config.step
    rounds, passes, candidates = [], [], []
    start = time.perf_counter()
    if engine == "fmu":
        if fmu_dir is None:
            raise ValueError("the fmu engine needs the folder of a SoftLayer FMU built for this nx")
        run = _fmu_worker(config, Path(fmu_dir), steps)
        walls = run["walls"]
        return {"engine": engine, "nx": nx, "steps": steps, "setup_s": run["setup_s"],
                "ms_per_step": 1e3 * float(np.sum(walls)) / steps, "ms_median": 1e3 * float(np.median(walls)),
                "contact_nodes": run["contact_nodes"], "candidates_max": None, "rounds_mean": None,
                "rounds_max": None, "passes_max": None, "column_solves": None, "operators_mb": None,
                "peak_rss_mb": _rss_mb(), "base_rss_mb": base}
    if engine == "reference":
        ref = MonolithicReference(config.layer, config.contact, config.disc, config.controller())
        ref.start_at_equilibrium(config.x0)
        integrator = ref.layer
        setup = time.perf_counter() - start
        walls = []
        for _ in range(steps):
            t0 = time.perf_counter()
            ref.step(h)
            walls.append(time.perf_counter() - t0)
            _solver_stats(integrator, rounds, passes, candidates)
    elif engine == "stepper":
        stepper = LayerStepper(config.layer, config.contact, config.disc.radius, max_substep=h)
        pose0 = stepper.set_equilibrium(config.x0, config.disc.weight)
        integrator = stepper.integrator
        setup = time.perf_counter() - start
        pose = _rolling(config, pose0)
        walls = []
        for k in range(steps):
            p0, p1 = pose(k * h), pose((k + 1) * h)
            t0 = time.perf_counter()
            stepper.step(h, p0, (p1 - p0) / h)
            walls.append(time.perf_counter() - t0)
            _solver_stats(integrator, rounds, passes, candidates)
    else:
        raise ValueError(f"engine must be 'reference', 'stepper' or 'fmu', got {engine!r}")
    operators = [integrator.model.static_operator, *integrator._operators.values()]
    return {"engine": engine, "nx": nx, "steps": steps, "setup_s": setup,
            "ms_per_step": 1e3 * float(np.sum(walls)) / steps, "ms_median": 1e3 * float(np.median(walls)),
            "contact_nodes": integrator.contact_node_count, "candidates_max": int(max(candidates)),
            "rounds_mean": float(np.mean(rounds)), "rounds_max": int(max(rounds)), "passes_max": int(max(passes)),
            "column_solves": int(sum(op.column_solves for op in operators)),
            "operators_mb": sum(op.nbytes for op in operators) / 1e6,
            "peak_rss_mb": _rss_mb(), "base_rss_mb": base}


ENGINES = ("reference", "stepper", "fmu")


def _spawn(engine: str, nx: int, steps: int, threads: int | None, fmu_dir: Path | None = None) -> dict:
    env = dict(os.environ)
    if threads is not None:
        env.update({name: str(threads) for name in THREAD_VARS})
    extra = [str(fmu_dir)] if fmu_dir is not None else []
    out = subprocess.run([sys.executable, __file__, "--worker", engine, str(nx), str(steps), *extra], env=env,
                         capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{engine} at nx = {nx} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _build_fmus(nx_values, where: Path, log) -> dict[int, Path]:
    """A SoftLayer FMU for each nx (its case's start values), each in its own folder under ``where``."""
    from softroll.build import build_all
    folders = {}
    for nx in nx_values:
        start = time.perf_counter()
        folders[nx] = where / f"nx{nx}"
        build_all(folders[nx], models=("SoftLayer",), log=None, config=_case(nx))
        log(f"  built SoftLayer.fmu for nx = {nx} ({time.perf_counter() - start:.1f} s)")
    return folders


def scaling(nx_values, steps: int, threads: int | None, log, repeats: int = 3) -> bool:
    log(f"(1) scaling: {steps} steps of 1.25 ms per run, one process per run, {repeats} runs of each (engine, nx) "
        f"in turn; BLAS threads {threads if threads is not None else 'as set'}; load average "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    runs: dict[tuple[str, int], list[dict]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_scaling_") as tmp:
        fmus = _build_fmus(nx_values, Path(tmp), log)
        for repeat in range(repeats):          # in turn, so that a slow spell of the machine hits every mesh
            for engine in ENGINES:
                for nx in nx_values:
                    row = _spawn(engine, nx, steps, threads, fmus[nx] if engine == "fmu" else None)
                    runs.setdefault((engine, nx), []).append(row)
                    log(f"  run {repeat + 1}/{repeats}: {engine} nx = {nx}: {row['ms_per_step']:.2f} ms/step")
    # each (engine, nx): its fastest run (a shared machine only ever adds time), with the median and the spread of
    # all its runs
    rows = []
    for (engine, nx), mine in runs.items():
        ordered = sorted(mine, key=lambda r: r["ms_per_step"])
        rows.append({**ordered[0], "spread": (ordered[0]["ms_per_step"], ordered[-1]["ms_per_step"]),
                     "median_run": ordered[len(ordered) // 2]["ms_per_step"]})
    log(f"\n{'engine':<10} {'nx':>5} {'ms/step':>8} {'min-max':>13} {'median':>7} {'x nx=' + str(nx_values[0]):>9} "
        f"{'set-up s':>8} {'contact':>7} {'cand.':>5} {'rounds':>11} {'columns':>7} {'ops MB':>6} {'peak MB':>8} "
        f"{'base MB':>7}")
    ok = True
    for engine in ENGINES:
        mine = [r for r in rows if r["engine"] == engine]
        first = mine[0]["ms_per_step"]
        for r in mine:
            spread = f"{r['spread'][0]:.2f}-{r['spread'][1]:.2f}"
            if r["rounds_mean"] is None:        # the fmu engine: no solver statistics
                solver = f"{'-':>5} {'-':>11} {'-':>7} {'-':>6}"
            else:
                solver = (f"{r['candidates_max']:>5} {r['rounds_mean']:>5.2f} / {r['rounds_max']:<3} "
                          f"{r['column_solves']:>7} {r['operators_mb']:>6.1f}")
            log(f"{engine:<10} {r['nx']:>5} {r['ms_per_step']:>8.2f} {spread:>13} {r['ms_median']:>7.2f} "
                f"{r['ms_per_step'] / first:>9.1f} {r['setup_s']:>8.2f} {r['contact_nodes']:>7} {solver} "
                f"{r['peak_rss_mb']:>8.0f} {r['base_rss_mb']:>7.0f}")
        last = mine[-1]
        if last["nx"] == 3200 and mine[0]["nx"] == 200:
            ratio = last["ms_per_step"] / first
            median_ratio = last["median_run"] / mine[0]["median_run"]
            time_ok, mem_ok = ratio <= 20.0, last["peak_rss_mb"] < 500.0
            log(f"  {engine}: ms/step at nx = 3200 is {ratio:.1f}x that at nx = 200, fastest runs (target <= 20): "
                f"{'PASS' if time_ok else 'FAIL'}; {median_ratio:.1f}x between the median runs; peak memory at "
                f"nx = 3200 {last['peak_rss_mb']:.0f} MB (target < 500 MB): {'PASS' if mem_ok else 'FAIL'}")
            ok &= time_ok and mem_ok
    log("  ms/step: mean over the run's steps, of the fastest of the repeats (min-max: all runs); median: that "
        "run's median step; rounds: active-set rounds per step (mean / max); columns: compliance columns solved "
        "(two banded solves each), in all; ops MB: the banded factors and compliance pools kept; peak MB: the "
        "process's peak resident memory, base MB: the same process before building the layer (for fmu: before "
        "loading the FMU); set-up s: the layer's start (for fmu: instantiation and initialisation)")
    return ok


def _order(values, nx_values):
    """Successive differences, the observed order of the last three meshes and a least-squares slope."""
    import numpy as np
    d = np.diff(np.asarray(values, float))
    last = math.log2(abs(d[-2]) / abs(d[-1])) if len(d) >= 2 and d[-1] != 0 and d[-2] != 0 else float("nan")
    keep = d != 0
    h = 1.0 / np.asarray(nx_values[1:], float)
    slope = float(np.polyfit(np.log(h[keep]), np.log(np.abs(d[keep])), 1)[0]) if keep.sum() >= 2 else float("nan")
    return d, last, slope


def refinement(nx_values, stop_time: float, log) -> list[dict]:
    import numpy as np
    from softroll.softlayer import ContactParameters, LayerModel, solve_static
    from softroll.run_reference import run_reference
    log(f"\n(2) refinement: Table I at 49.05 N and 98.1 N (statics, disc at the layer centre), Case 2 "
        f"({stop_time:g} s, the monolithic reference)")
    rows = []
    for nx in nx_values:
        config = _case(nx, stop_time)
        start = time.perf_counter()
        model = LayerModel(config.layer)
        contact = ContactParameters()
        s49 = solve_static(model, contact, config.disc.radius, config.layer.length / 2, 49.05)
        s98 = solve_static(model, contact, config.disc.radius, config.layer.length / 2, 98.1)
        roll = run_reference(config)
        s = roll.series
        moving = (s["t"] > 0.0) & (s["t"] <= min(1.0, stop_time))
        t_mid = min(0.5, stop_time)
        rows.append({"nx": nx, "deformation_mm": s49.max_deformation * 1e3, "nodes": s49.contact_nodes,
                     "width_mm": s49.contact_width * 1e3, "penetration_um": (s98.sinkage - s98.max_deformation) * 1e6,
                     "sinkage_mid_mm": float(np.interp(t_mid, s["t"], s["sinkage"])) * 1e3,
                     "sinkage_mean_mm": float(np.mean(s["sinkage"])) * 1e3,
                     "roll_width_mm": float(np.mean(s["contact_width"][moving])) * 1e3,
                     "x_final_mm": float(s["x"][-1]) * 1e3, "wall_s": time.perf_counter() - start})
        log(f"  nx = {nx}: {rows[-1]['wall_s']:.1f} s")
    cols = [("deformation_mm", "49.05 N defl. [mm]", "{:.5f}"), ("nodes", "nodes", "{:d}"),
            ("width_mm", "width [mm]", "{:.3f}"), ("penetration_um", "pen. 98.1 N [um]", "{:.4f}"),
            ("sinkage_mid_mm", f"sink t={min(0.5, stop_time):g} [mm]", "{:.5f}"),
            ("sinkage_mean_mm", "sink mean [mm]", "{:.5f}"), ("roll_width_mm", "roll width [mm]", "{:.3f}"),
            ("x_final_mm", "x end [mm]", "{:.5f}")]
    log("\n" + f"{'nx':>5} " + " ".join(f"{label:>18}" for _, label, _ in cols))
    for r in rows:
        log(f"{r['nx']:>5} " + " ".join(f"{fmt.format(r[key]):>18}" for key, _, fmt in cols))
    if len(rows) >= 3:
        nxs = [r["nx"] for r in rows]
        orders = [_order([r[key] for r in rows], nxs) for key, _, _ in cols]
        counts = [key == "nodes" for key, _, _ in cols]              # no order for a node count
        for i in range(len(rows) - 1):
            log(f"{'d' + str(i + 1):>5} " + " ".join(f"{d[i]:>+18.2e}" for d, _, _ in orders))
        log(f"{'p':>5} " + " ".join(f"{'-' if c else f'{p:.2f}':>18}" for (_, p, _), c in zip(orders, counts))
            + f"   (observed order of nx = {nxs[-3]}, {nxs[-2]}, {nxs[-1]})")
        log(f"{'fit':>5} " + " ".join(f"{'-' if c else f'{q:.2f}':>18}" for (_, _, q), c in zip(orders, counts))
            + "   (least-squares slope of log |d| against log h)")
        rel = [abs(r[key] / rows[-1][key] - 1) for r in rows[:1] for key in ("deformation_mm", "sinkage_mid_mm")]
        log(f"  nx = {nxs[0]} against nx = {nxs[-1]}: Table I 49.05 N {rel[0] * 100:.3f} %, Case 2 sinkage "
            f"{rel[1] * 100:.3f} %")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", nargs="+", metavar="ARG", help=argparse.SUPPRESS)   # ENGINE NX STEPS [FMU_DIR]
    ap.add_argument("--nx", type=int, nargs="+", default=list(NX), help="meshes (elements along x)")
    ap.add_argument("--steps", type=int, default=240, help="steps per scaling run (1.25 ms each)")
    ap.add_argument("--blas-threads", type=int, default=1, help="BLAS threads of the scaling runs (0: as set)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each (engine, nx), in turn; the fastest is shown")
    ap.add_argument("--no-scaling", action="store_true", help="skip part (1)")
    ap.add_argument("--no-refine", action="store_true", help="skip part (2)")
    ap.add_argument("--stop-time", type=float, default=2.0, help="simulated time of Case 2 in part (2) [s]")
    args = ap.parse_args(argv)
    if args.worker:
        engine, nx, steps, *fmu_dir = args.worker
        print(json.dumps(run_worker(engine, int(nx), int(steps), Path(fmu_dir[0]) if fmu_dir else None)))
        return 0
    if args.blas_threads:            # before numpy is imported: the refinement runs in this process
        os.environ.update({name: str(args.blas_threads) for name in THREAD_VARS})
    log = lambda s: print(s, flush=True)  # noqa: E731
    ok = True
    if not args.no_scaling:
        if args.repeats < 1:
            ap.error(f"--repeats must be >= 1, got {args.repeats}")
        ok &= scaling(args.nx, args.steps, args.blas_threads or None, log, args.repeats)
    if not args.no_refine:
        refinement(args.nx, args.stop_time, log)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main())
