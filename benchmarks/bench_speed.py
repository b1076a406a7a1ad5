"""Benchmark: Case 2 at nx = 200 against real time, beside the code before the compiled kernel.

Measures, in one run and interleaved (so that the machine's load falls alike on both):
  reference   ``run_reference(RollConfig())``: the monolithic reference, 2 s of Case 2 at its 1.25 ms step;
  cosim       ``run_cosim(RollConfig())``: the default co-simulation (Gauss-Seidel, 1.25 ms) of the three FMUs;
  large step  ``run_cosim(RollConfig(), "interface-jacobian")``: the interface-Jacobian master at its Case 2 step
              (``COSIM_STEP``), today's code only (issue 22: at least 2x the default's speed in the same run,
              and 5x real time);
each with today's code and with the code at ``--baseline`` (default: the commit before the compiled kernel,
checked out into a temporary git worktree and run in a child process from there, with FMUs of its own), one run
per process, as a user's first run. The wall times are those the runs report: the reference's stepping (its
static start excluded), and the co-simulation's whole ``simulate`` call, the three FMUs' instantiation and
initialisation included (the table also prints that start-up part, ``RollResult.cosim.setup_s``, which runs to
the end of the first macro step); medians of ``--repeats`` runs.

Targets (issue 12): the reference >= 4x real time (2 s in <= 0.5 s) and the default co-simulation >= 2x
real time (2 s in <= 1 s), on the 2-core machine.

Before the timings it profiles one run of each with cProfile and prints the five lines of largest own time
(where the time goes), and it says which contact kernel runs (``softlayer.kernel``).

Run from the repository root: ``python benchmarks/bench_speed.py`` (about a minute on a calm machine; it first
builds both codes' FMUs). ``--no-baseline`` measures today's code alone. BLAS runs single-threaded
(OPENBLAS_NUM_THREADS=1 and the like): the solves are small and a shared machine makes threaded BLAS erratic.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the code before the compiled kernel and the step fast path (issue 12, part 4)
BASELINE = "140a0b8"
TARGETS_S = {"reference": 0.5, "cosim": 1.0}          # wall [s] for the 2 s of Case 2
ENGINES = ("reference", "cosim", "large step", "instantiate")
TODAY_ONLY = ("large step",)                           # engines the baseline code does not have
MAX_EXTRA_INSTANTIATION_S = 1.0                        # the kernel may add at most this to an FMU's start
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

#: the child process: one run of ``engine`` in the checkout it is started in; prints {"wall_s": ...}.
#: "instantiate" times the SoftLayer FMU from fmi2Instantiate to fmi2ExitInitializationMode through fmpy, in a
#: process that has imported nothing of softroll (the FMU imports its bundled packages, as in any host)
WORKER = """
import json, os, sys, time
engine = sys.argv[1]
if engine == "instantiate":
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path = os.path.join(os.environ["SOFTROLL_FMU_DIR"], "SoftLayer.fmu")
    md = read_model_description(path)
    unzipped = extract(path)
    start = time.perf_counter()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="softlayer")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    wall = time.perf_counter() - start
    fmu.doStep(0.0, 1.25e-3)
    fmu.terminate()
    fmu.freeInstance()
    print(json.dumps({"wall_s": wall}))
    sys.exit(0)
from softroll.scenarios import RollConfig
if engine == "reference":
    from softroll.run_reference import run_reference
    result = run_reference(RollConfig())
else:
    from softroll.build import ensure_fmus
    from softroll.run_cosim import run_cosim
    ensure_fmus()
    result = run_cosim(RollConfig(), *(("interface-jacobian",) if engine == "large step" else ()))
print(json.dumps({"wall_s": result.wall_s, "setup_s": result.cosim.setup_s if result.cosim else 0.0}))
"""


def _environment(root: Path, fmu_dir: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(root), SOFTROLL_FMU_DIR=str(fmu_dir))
    for name in THREAD_VARS:
        env.setdefault(name, "1")
    return env


def _run(engine: str, root: Path, fmu_dir: Path) -> dict:
    """{"wall_s": wall [s], "setup_s": its start-up part [s] (0 where none)} of one run of ``engine`` in a child
    process started in ``root``."""
    out = subprocess.run([sys.executable, "-c", WORKER, engine], cwd=root, env=_environment(root, fmu_dir),
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{engine} in {root} failed:\n{out.stderr[-2000:]}")
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    return {"wall_s": float(figures["wall_s"]), "setup_s": float(figures.get("setup_s", 0.0))}


def _profile(engine: str, lines: int = 5) -> str:
    """The ``lines`` entries of largest own time of one run of ``engine`` in this process, as cProfile prints."""
    from softroll.scenarios import RollConfig
    if engine == "reference":
        from softroll.run_reference import run_reference as run
    else:
        from softroll.build import ensure_fmus
        from softroll.run_cosim import run_cosim as run
        ensure_fmus()
    run(RollConfig(stop_time=0.05))                       # imports and first calls outside the profile
    profile = cProfile.Profile()
    profile.enable()
    run(RollConfig())
    profile.disable()
    text = io.StringIO()
    pstats.Stats(profile, stream=text).sort_stats("tottime").print_stats(lines)
    body = text.getvalue().splitlines()
    start = next(i for i, line in enumerate(body) if line.lstrip().startswith("ncalls"))
    total = next(line.strip() for line in body if "function calls" in line)
    return "\n".join([f"    {total}"] + [f"    {line}" for line in body[start:start + lines + 1]])


def _worktree(rev: str, where: Path) -> Path:
    path = where / "baseline"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), rev], check=True,
                   capture_output=True, text=True)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs of each engine and code (default 3)")
    parser.add_argument("--baseline", default=BASELINE, help=f"git revision to compare with (default {BASELINE})")
    parser.add_argument("--no-baseline", action="store_true", help="measure today's code alone")
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args(argv)
    for name in THREAD_VARS:
        os.environ.setdefault(name, "1")
    from softroll.softlayer import kernel
    print(f"contact kernel: {kernel.NAME}" + (f" ({kernel.REASON})" if kernel.REASON else ""))
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    for engine in ("reference", "cosim"):
        print(f"profile of one {engine} run, top 5 by own time:\n{_profile(engine)}", flush=True)

    with tempfile.TemporaryDirectory(prefix="bench_speed_") as tmp:
        tmp = Path(tmp)
        codes = {"today": (ROOT, tmp / "fmus_today")}
        if not args.no_baseline:
            try:
                codes["baseline"] = (_worktree(args.baseline, tmp), tmp / "fmus_baseline")
            except (OSError, subprocess.CalledProcessError) as exc:
                print(f"no baseline ({getattr(exc, 'stderr', '') or exc}); measuring today's code alone")
        try:
            runs = [(code, engine) for engine in ENGINES for code in codes
                    if not (code == "baseline" and engine in TODAY_ONLY)]
            for code, engine in runs:                       # warm-up: builds each code's FMUs once
                _run(engine, *codes[code])
            walls = {key: [] for key in runs}
            setups = {key: [] for key in walls}
            for repeat in range(args.repeats):
                for code, engine in runs:
                    figures = _run(engine, *codes[code])
                    walls[code, engine].append(figures["wall_s"])
                    setups[code, engine].append(figures["setup_s"])
                print(f"  repeat {repeat + 1}/{args.repeats} done (load {os.getloadavg()[0]:.2f})", flush=True)
        finally:
            if "baseline" in codes:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(codes["baseline"][0])],
                               capture_output=True)

    simulated = 2.0
    median = {key: statistics.median(values) for key, values in walls.items()}
    print(f"\nCase 2, nx = 200, {simulated:g} s simulated: wall [s], median (min) of {args.repeats} interleaved runs "
          f"(the reference's stepping; the co-simulation's whole run, its FMUs' start-up included); baseline = "
          f"{args.baseline}")
    print(f"{'':<26}{'today':>16}{'baseline':>18}{'speed-up':>10}{'real time':>11}   target")
    out, ok = {}, True
    for engine, label in (("reference", "reference (monolithic)"), ("cosim", "co-simulation (default)")):
        today = median["today", engine]
        row = {"today_s": walls["today", engine], "real_time_factor": simulated / today}
        line = f"{label:<26}{today:9.3f} ({min(walls['today', engine]):.3f})"
        if ("baseline", engine) in median:
            before = median["baseline", engine]
            row.update(baseline_s=walls["baseline", engine], speed_up=before / today)
            line += f"{before:11.3f} ({min(walls['baseline', engine]):.3f}){before / today:9.2f}x"
        else:
            line += " " * 28
        met = today <= TARGETS_S[engine]
        ok &= met
        start_up = (f"; start-up {statistics.median(setups['today', engine]):.3f} s of it"
                    if engine == "cosim" else "")
        print(f"{line}{simulated / today:10.2f}x   <= {TARGETS_S[engine]:g} s ({simulated / TARGETS_S[engine]:g}x real "
              f"time): {'met' if met else 'NOT met'}{start_up}")
        if engine == "cosim":
            row["setup_s"] = setups["today", engine]
        out[engine] = row
    large, default = median["today", "large step"], median["today", "cosim"]
    speed = default / large
    met = speed >= 2.0 and simulated / large >= 5.0
    ok &= met
    out["large step"] = {"today_s": walls["today", "large step"], "speed_vs_default": speed,
                         "real_time_factor": simulated / large}
    print(f"{'co-sim. (interf.-Jacobian)':<26}{large:9.3f} ({min(walls['today', 'large step']):.3f})" + " " * 28
          + f"{simulated / large:10.2f}x   >= 2x the default's speed ({speed:.2f}x) and >= 5x real time: "
          f"{'met' if met else 'NOT met'}")
    today = median["today", "instantiate"]
    line = f"{'SoftLayer FMU start':<26}{today:9.3f} ({min(walls['today', 'instantiate']):.3f})"
    out["instantiate"] = {"today_s": walls["today", "instantiate"]}
    if ("baseline", "instantiate") in median:
        extra = today - median["baseline", "instantiate"]
        out["instantiate"].update(baseline_s=walls["baseline", "instantiate"], extra_s=extra)
        met = extra <= MAX_EXTRA_INSTANTIATION_S
        ok &= met
        line += (f"{median['baseline', 'instantiate']:11.3f} ({min(walls['baseline', 'instantiate']):.3f})   "
                 f"{extra:+.3f} s           at most +{MAX_EXTRA_INSTANTIATION_S:g} s: {'met' if met else 'NOT met'}")
    print(line + "   (fmi2Instantiate to fmi2ExitInitializationMode)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
