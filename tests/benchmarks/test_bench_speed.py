"""benchmarks/bench_speed.py: its child-process worker times each engine and the FMU start, its profile prints the
top entries, and its baseline is a revision this repository has."""
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

_path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_speed.py"
_spec = importlib.util.spec_from_file_location("bench_speed", _path)
bench = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("bench_speed", bench)
_spec.loader.exec_module(bench)


def test_the_worker_times_each_engine_and_the_fmu_start(fmu_dir):
    for engine, limit in (("reference", 60.0), ("instantiate", 30.0)):
        figures = bench._run(engine, bench.ROOT, fmu_dir)
        assert 0.0 < figures["wall_s"] < limit and figures["setup_s"] == 0.0     # no start-up part of its own
    figures = bench._run("cosim", bench.ROOT, fmu_dir)          # its wall includes the FMUs' start-up
    assert 0.0 < figures["setup_s"] < figures["wall_s"] < 60.0


def test_the_profile_prints_its_five_largest_entries():
    text = bench._profile("reference")
    lines = text.splitlines()
    assert "function calls" in lines[0] and lines[1].split()[0] == "ncalls" and len(lines) == 7


def test_the_baseline_revision_is_in_the_history():
    """(A shallow clone lacks it: the benchmark then measures today's code alone, and says so.)"""
    git = ["git", "-C", str(bench.ROOT)]
    shallow = subprocess.run(git + ["rev-parse", "--is-shallow-repository"], capture_output=True, text=True)
    if shallow.returncode != 0 or shallow.stdout.strip() == "true":
        pytest.skip("not a git checkout with its history")
    rev = subprocess.run(git + ["rev-parse", "--verify", f"{bench.BASELINE}^{{commit}}"], capture_output=True,
                         text=True)
    assert rev.returncode == 0, rev.stderr
