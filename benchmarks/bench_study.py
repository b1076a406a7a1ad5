"""Benchmark: an 8-case study (reference engine, 1.5 s of Case 2 each) serially in this process, then on a
Dask LocalCluster of 2 single-threaded worker processes; prints both wall times and the speed-up (target
>= 1.7x on the 2-core machine). Each run starts from empty caches, so every case really runs.

Usage: ``python benchmarks/bench_study.py [--workers 2]``. Timings are printed, never asserted.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from softroll.study import Study, run  # noqa: E402

STUDY = Study("bench", vary={"mass": (2.0, 3.0, 4.0, 5.0), "duration": (0.75, 1.0)}, fixed={"stop_time": 1.5})


def _warm_up() -> None:
    """Import what a case runs (numpy, scipy, the physics), so that the timings compare running, not importing."""
    import softroll.cache  # noqa: F401
    import softroll.run_cosim  # noqa: F401


def _timed(client, folder: Path) -> tuple[float, list]:
    start = time.perf_counter()
    table = run(STUDY, client, cache=folder / "rows")
    return time.perf_counter() - start, table.rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    args = parser.parse_args()
    from dask.distributed import Client, LocalCluster

    with tempfile.TemporaryDirectory(prefix="softroll_bench_study_") as tmp:
        os.environ["SOFTROLL_CACHE"] = str(Path(tmp) / "serial")       # an empty reference cache for each run
        _warm_up()
        serial, rows = _timed(None, Path(tmp) / "serial")
        print(f"serial, in process: {len(rows)} cases in {serial:.2f} s")
        os.environ["SOFTROLL_CACHE"] = str(Path(tmp) / "cluster")      # set before the workers start
        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            client.run(_warm_up)                                          # part of the cluster's start-up
            parallel, distributed = _timed(client, Path(tmp) / "cluster")
        same = [{k: v for k, v in r.items() if k not in ("host", "wall_s")} for r in rows] == \
               [{k: v for k, v in r.items() if k not in ("host", "wall_s")} for r in distributed]
        print(f"LocalCluster, {args.workers} workers x 1 thread: {len(distributed)} cases in {parallel:.2f} s "
              f"(cluster start-up and the workers' imports excluded, as the serial run's)")
        print(f"speed-up {serial / parallel:.2f}x (target >= 1.7x); identical results: {same}")


if __name__ == "__main__":
    main()
