"""Benchmark: ``softroll roll --engine reference`` at the default mesh, the whole command and its phases.

Measures, each in a fresh child process (as a user's run), best and median of ``--repeats``:
  command        ``softroll roll --engine reference --quiet``: the wall time of the whole command, Python's
                 start included
  no-animation   the same with ``--no-animation``: what skipping the GIF saves
  phases         one process that runs the command's steps one after the other and times each: start-up
                 (importing the CLI, the reference and the figures), the simulation (``run_reference``), the
                 CSV, Fig. 6, Fig. 7 and the GIF (51 frames)
``--tree DIR`` times, beside this tree's code and interleaved with it, the code of another source tree (an older
commit exported with ``git archive REV | tar -x -C DIR``, plus the compiled ``softlayer/_kernel*.so``), so that
the machine's load falls alike on both.

Target (issue 20): the whole command in at most 3 s on a calm machine. A shared machine's load inflates every
figure; the best of the runs is the one to compare with the target. Prints the figures (and ``--json`` writes
them); the exit code is 0 when the target is met by the best run.

Run from the repository root: ``python benchmarks/bench_outputs.py`` (about a minute).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 3.0                                  # the whole command [s], on a calm machine
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
PHASES = ("start-up", "simulation", "csv", "fig6", "fig7", "gif")

#: the child process of the phases: the steps of ``softroll roll --engine reference`` one after the other, each
#: timed; prints {phase: wall [s]}. Uses only functions that older trees have too.
WORKER = """
import json, sys, tempfile, time
from pathlib import Path
walls, start = {}, time.perf_counter()
import softroll.cli
from softroll.run_reference import run_reference
from softroll.scenarios import RollConfig
from softroll.output import write_series_csv
from softroll.figures import animate_roll, plot_fig6, plot_fig7
walls["start-up"] = time.perf_counter() - start
def timed(name, call):
    start = time.perf_counter()
    value = call()
    walls[name] = time.perf_counter() - start
    return value
result = timed("simulation", lambda: run_reference(RollConfig()))
cfg = result.config
with tempfile.TemporaryDirectory() as out:
    out = Path(out)
    timed("csv", lambda: write_series_csv(result.series, out / "series.csv"))
    timed("fig6", lambda: plot_fig6(result.series, out / "fig6.png"))
    timed("fig7", lambda: plot_fig7(result.snapshots, cfg.disc.radius, cfg.layer.thickness, out / "fig7.png"))
    timed("gif", lambda: animate_roll(result.frames, cfg.disc.radius, cfg.layer.thickness, out / "roll.gif"))
walls["frames"] = len(result.frames)
print(json.dumps(walls))
"""


def _environment(root: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(root))
    for name in THREAD_VARS:
        env.setdefault(name, "1")
    return env


def _child(args: list[str], root: Path, cwd: Path) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, *args], cwd=cwd, env=_environment(root), capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(args[:3])} in {root} failed:\n{out.stderr[-2000:]}")
    return out


def command_s(root: Path, work: Path, *extra: str) -> float:
    """Wall time [s] of ``softroll roll --engine reference --quiet *extra`` in a child process of ``root``'s code."""
    start = time.perf_counter()
    _child(["-m", "softroll.cli", "roll", "--engine", "reference", "--quiet", "--out", str(work), *extra], root, work)
    return time.perf_counter() - start


def phases_s(root: Path, work: Path) -> dict:
    """{phase: wall [s]} of one child process of ``root``'s code running the command's steps (:data:`WORKER`)."""
    return json.loads(_child(["-c", WORKER], root, work).stdout.strip().splitlines()[-1])


def _row(label: str, values: list[float], width: int = 26) -> str:
    return f"{label:<{width}}{min(values):8.3f} {statistics.median(values):8.3f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="runs of each measure (default 5)")
    parser.add_argument("--tree", type=Path, help="another source tree to time beside this one (e.g. an older commit)")
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args(argv)
    trees = {"this tree": ROOT} | ({"--tree": args.tree.resolve()} if args.tree else {})
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; {args.repeats} runs of each, interleaved")
    figures: dict = {code: {"command": [], "no-animation": [], **{p: [] for p in PHASES}} for code in trees}
    with tempfile.TemporaryDirectory(prefix="bench_outputs_") as tmp:
        for repeat in range(args.repeats):
            for code, root in trees.items():
                work = Path(tmp) / f"{code}-{repeat}"
                work.mkdir()
                figures[code]["command"].append(command_s(root, work))
                figures[code]["no-animation"].append(command_s(root, work, "--no-animation"))
                for phase, wall in phases_s(root, work).items():
                    if phase in PHASES:
                        figures[code][phase].append(wall)
            print(f"  run {repeat + 1}/{args.repeats} done (load {os.getloadavg()[0]:.2f})", flush=True)

    print(f"\nsoftroll roll --engine reference (Case 2, nx = 200, 2 s simulated, 51 GIF frames): wall [s]")
    print(f"{'':<26}" + "".join(f"{code + ': best':>14}{'median':>9}" for code in trees))
    for measure in ("command", "no-animation", *PHASES):
        label = {"command": "whole command", "no-animation": "  with --no-animation"}.get(measure, f"  {measure}")
        print(f"{label:<26}" + "".join(f"{min(figures[c][measure]):14.3f}{statistics.median(figures[c][measure]):9.3f}"
                                       for c in trees))
    this = figures["this tree"]
    print(f"--no-animation saves {min(this['command']) - min(this['no-animation']):.2f} s (best against best; the "
          f"GIF phase alone: best {min(this['gif']):.2f} s)")
    best = min(this["command"])
    met = best <= TARGET_S
    print(f"target: the whole command in <= {TARGET_S:g} s on a calm machine: best {best:.2f} s, "
          f"{'met' if met else 'NOT met'}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
