"""Memory growth of the softroll FMUs (the issue's target: < 5 MB each; this script prints, asserts nothing).

(a) instantiate/free cycles of each FMU (Disc, Controller, SoftLayer), the library loaded once: bare, and
    the full life cycle (instantiate, set up, initialise, one step, terminate, free);
(b) a long co-simulation: Disc.fmu and Controller.fmu coupled by plain FMI calls (get the disc's
    actuator.x/v, set them on the controller, get its actuator.F, set it on the disc, doStep both).

Growth is the resident set size (VmRSS, /proc/self/status) after the measured run minus after a warm-up,
in one process that hosts the FMUs through fmpy, as a Python master would. SoftLayer is measured with
fewer cycles when 1,000 would take longer than ``--budget`` seconds (the output says so).

Usage: ``python benchmarks/bench_leaks.py [--cycles 1000] [--steps 100000] [--budget 60] [--fmu-dir DIR]``
"""
from __future__ import annotations

import argparse
import gc
import sys
import tempfile
import time
from pathlib import Path

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE, fmi2Real, fmi2ValueReference)

from softroll.cosim.fmu import fmi2_functions

WARMUP = 20         # cycles (or 1/20 of the steps) run before the first reading


def rss_mb() -> float:
    """Resident set size of this process [MB] (VmRSS of /proc/self/status)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status (Linux only)")


def _callbacks() -> fmi2CallbackFunctions:
    """Callbacks with a logger that drops the messages (the benchmark must not accumulate them)."""
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, message: None)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return cb


class Loaded:
    """One FMU extracted and its library loaded once; ``new()`` instantiates, ``free()`` frees (raw calls)."""

    def __init__(self, fmu: Path, root: Path):
        self.folder = extract(str(fmu), str(root / fmu.stem))
        self.md = read_model_description(self.folder)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.folder,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=fmu.stem.lower())
        self.callbacks = _callbacks()

    def new(self) -> None:
        self.fmu.instantiate(callbacks=self.callbacks)

    def free(self) -> None:
        self.fmu.fmi2FreeInstance(self.fmu.component)
        self.fmu.component = None

    def initialize(self) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()


def cycle(loaded: Loaded, full: bool, dt: float = 1e-4) -> None:
    """One instantiate/free cycle; ``full``: initialised, stepped once by dt [s] and terminated in between."""
    loaded.new()
    if full:
        loaded.initialize()
        loaded.fmu.doStep(0.0, dt)
        loaded.fmu.terminate()
    loaded.free()


def cycles(loaded: Loaded, n: int, full: bool) -> tuple[float, float, float]:
    """(RSS growth [MB] over n cycles after the warm-up, the same after gc.collect(), seconds per cycle)."""
    for _ in range(WARMUP):
        cycle(loaded, full)
    gc.collect()
    before = rss_mb()
    start = time.perf_counter()
    for _ in range(n):
        cycle(loaded, full)
    elapsed = time.perf_counter() - start
    grown = rss_mb() - before
    gc.collect()
    return grown, rss_mb() - before, elapsed / n


def cosim(disc: Loaded, controller: Loaded, steps: int, dt: float = 1e-3) -> tuple[float, float]:
    """(RSS growth [MB] over ``steps`` coupled steps after a warm-up, seconds per step)."""
    disc.new()
    controller.new()
    disc.initialize()
    controller.initialize()
    d, c = fmi2_functions(disc.fmu), fmi2_functions(controller.fmu)   # raw ctypes calls: no fmpy wrapper per call
    dc, cc = disc.fmu.component, controller.fmu.component
    motion_vr = (fmi2ValueReference * 2)(disc.vr["actuator.x"], disc.vr["actuator.v"])
    measured_vr = (fmi2ValueReference * 2)(controller.vr["actuator.x"], controller.vr["actuator.v"])
    force_out_vr = (fmi2ValueReference * 1)(controller.vr["actuator.F"])
    force_in_vr = (fmi2ValueReference * 1)(disc.vr["actuator.F"])
    motion, force = (fmi2Real * 2)(), (fmi2Real * 1)()
    t = 0.0

    def run(n: int) -> None:
        nonlocal t
        for _ in range(n):
            status = (d["fmi2GetReal"](dc, motion_vr, 2, motion) | c["fmi2SetReal"](cc, measured_vr, 2, motion)
                      | c["fmi2GetReal"](cc, force_out_vr, 1, force) | d["fmi2SetReal"](dc, force_in_vr, 1, force)
                      | d["fmi2DoStep"](dc, t, dt, 1) | c["fmi2DoStep"](cc, t, dt, 1))
            if status:
                raise RuntimeError(f"an FMI call failed at t = {t:g} s (status bits {status})")
            t += dt

    run(max(steps // 20, 1))
    gc.collect()
    before = rss_mb()
    start = time.perf_counter()
    run(steps)
    elapsed = time.perf_counter() - start
    grown = rss_mb() - before
    disc.fmu.terminate()
    controller.fmu.terminate()
    disc.free()
    controller.free()
    return grown, elapsed / steps


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=1000, help="instantiate/free cycles per FMU")
    parser.add_argument("--steps", type=int, default=100_000, help="co-simulation steps (Disc + Controller)")
    parser.add_argument("--budget", type=float, default=60.0,
                        help="seconds allowed for the cycles of one FMU; fewer cycles where 1,000 would exceed it")
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="FMUs to measure, used as they are (default: softroll's, rebuilt if stale)")
    args = parser.parse_args(argv)
    if args.fmu_dir is None:         # softroll (and its physics packages) only then: the FMUs run their own copies
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from softroll.build import ensure_fmus
    fmu_dir = args.fmu_dir or ensure_fmus(log=print)
    print(f"FMUs: {fmu_dir}    RSS at start: {rss_mb():.1f} MB")
    with tempfile.TemporaryDirectory(prefix="bench_leaks_") as tmp:
        loaded = {m: Loaded(fmu_dir / f"{m}.fmu", Path(tmp)) for m in ("Disc", "Controller", "SoftLayer")}
        print(f"\n(a) instantiate/free cycles (after {WARMUP} warm-up cycles)")
        print(f"{'FMU':<11} {'cycle':<6} {'cycles':>7} {'ms/cycle':>9} {'RSS growth [MB]':>16} {'after gc [MB]':>14} "
              f"{'per cycle [kB]':>15}")
        for model, item in loaded.items() if args.cycles > 0 else ():
            for full in (False, True):
                n = args.cycles
                cycle(item, full)           # the first instance imports the slave's code: not timed
                start = time.perf_counter()
                for _ in range(3):
                    cycle(item, full)
                once = (time.perf_counter() - start) / 3
                note = ""
                if once * n > args.budget:
                    n = max(int(args.budget / once), 20)
                    note = f"  (fewer: {once * 1e3:.0f} ms each, {args.cycles} would take {once * args.cycles:.0f} s)"
                grown, collected, per = cycles(item, n, full)
                print(f"{model:<11} {'full' if full else 'bare':<6} {n:>7} {per * 1e3:>9.2f} {grown:>16.2f} "
                      f"{collected:>14.2f} {grown * 1024 / n:>15.2f}{note}", flush=True)
        print(f"\n(b) Disc + Controller co-simulation, dt = 1 ms (after {max(args.steps // 20, 1)} warm-up steps)")
        grown, per = cosim(loaded["Disc"], loaded["Controller"], args.steps)
        print(f"{args.steps} steps: {per * 1e6:.1f} us/step, RSS growth {grown:.2f} MB "
              f"({grown * 1024 * 1024 / args.steps:.1f} B/step)")
        print(f"\nRSS at end: {rss_mb():.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
