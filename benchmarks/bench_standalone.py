"""Benchmark: standalone FMUs (``softroll build --standalone``) against the ordinary ones.

For each FMU: its size [MB], its start-up (fmi2Instantiate to fmi2ExitInitializationMode, in a fresh host
process, where the standalone FMU starts its model process) and its cost per step (set the inputs, fmi2DoStep,
read three outputs, at a 1 ms step from the Case 2 start; the median step of a run) [us], each the best of
``--repeats`` runs in child processes, interleaved so that the machine's load falls alike on both kinds.

Targets (issue 21): SoftLayer at most 80 MB, the others at most 40 MB; per step at most 1.3x the ordinary FMU.
Prints the figures (``--json FILE`` writes them); exit 0 when every target is met.

Run from the repository root: ``python benchmarks/bench_standalone.py`` (about a minute, the builds included).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

LIMIT_MB = {"SoftLayer": 80.0, "Disc": 40.0, "Controller": 40.0}
STEP_RATIO = 1.3

#: one host process: instantiate and initialise the FMU (timed), then ``steps`` steps (timed); prints both
HOST = r"""
import json, sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, steps = sys.argv[1], int(sys.argv[2])
folder = extract(path)
md = read_model_description(folder)
inputs = [v for v in md.modelVariables if v.causality == "input"]
outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"][:3]
start = time.perf_counter()
fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="bench")
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
started = time.perf_counter() - start
refs, values = [v.valueReference for v in inputs], [float(v.start) for v in inputs]
times = []
for k in range(steps):
    start = time.perf_counter()
    fmu.setReal(refs, values)
    fmu.doStep(k * 1e-3, 1e-3)
    fmu.getReal(outputs)
    times.append(time.perf_counter() - start)
per_step = sorted(times)[len(times) // 2]           # the median: a step the machine's other work missed
fmu.terminate()
fmu.freeInstance()
print(json.dumps({"start_s": started, "step_us": per_step * 1e6}))
"""


def _host(fmu: Path, steps: int) -> dict:
    run = subprocess.run([sys.executable, "-c", HOST, str(fmu), str(steps)], capture_output=True, text=True,
                         timeout=600)
    if run.returncode != 0:
        raise RuntimeError(f"{fmu}: {run.stderr[-2000:]}")
    return json.loads(run.stdout.splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs of each, best kept (default 3)")
    parser.add_argument("--steps", type=int, default=300, help="steps per run (default 300)")
    parser.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = parser.parse_args(argv)
    from softroll.build import build_all, build_standalone_all

    with tempfile.TemporaryDirectory(prefix="bench_standalone_") as tmp:
        ordinary, standalone = Path(tmp) / "ordinary", Path(tmp) / "standalone"
        build_all(ordinary, log=None)
        build_standalone_all(standalone, log=None)
        figures, met = {}, True
        for model, limit in LIMIT_MB.items():
            runs = {"ordinary": [], "standalone": []}
            for _ in range(args.repeats):                   # interleaved
                for kind, folder in (("ordinary", ordinary), ("standalone", standalone)):
                    runs[kind].append(_host(folder / f"{model}.fmu", args.steps))
            best = {kind: {key: min(r[key] for r in rs) for key in ("start_s", "step_us")}
                    for kind, rs in runs.items()}
            size = {kind: (folder / f"{model}.fmu").stat().st_size / 1e6
                    for kind, folder in (("ordinary", ordinary), ("standalone", standalone))}
            ratio = best["standalone"]["step_us"] / best["ordinary"]["step_us"]
            ok_size, ok_step = size["standalone"] <= limit, ratio <= STEP_RATIO
            met &= ok_size and ok_step
            figures[model] = {"size_MB": size, "start_s": {k: v["start_s"] for k, v in best.items()},
                              "step_us": {k: v["step_us"] for k, v in best.items()}, "step_ratio": ratio}
            print(f"{model:10s} size {size['standalone']:5.1f} MB (ordinary {size['ordinary']:4.1f} MB; target "
                  f"<= {limit:g}: {'met' if ok_size else 'NOT met'})  start-up {best['standalone']['start_s']:.3f} s "
                  f"(ordinary {best['ordinary']['start_s']:.3f} s)  per step {best['standalone']['step_us']:6.1f} us "
                  f"(ordinary {best['ordinary']['step_us']:6.1f} us, {ratio:.2f}x; target <= {STEP_RATIO}x: "
                  f"{'met' if ok_step else 'NOT met'})")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
