"""benchmarks/bench_scaling.py on small meshes: both parts run and print their tables, and a worker reports the
figures the scaling table needs."""
import importlib.util
import sys
from pathlib import Path

import pytest

_path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_scaling.py"
_spec = importlib.util.spec_from_file_location("bench_scaling", _path)
bench = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("bench_scaling", bench)
_spec.loader.exec_module(bench)


def test_worker_reports_time_memory_and_solver_statistics(tmp_path):
    for engine in ("reference", "stepper"):
        row = bench.run_worker(engine, 100, 8)
        assert row["ms_per_step"] > 0 and row["peak_rss_mb"] >= row["base_rss_mb"] > 0
        assert 3 <= row["contact_nodes"] <= row["candidates_max"]
        assert 1 <= row["rounds_max"] <= 3 and row["passes_max"] >= 1 and row["column_solves"] > 0
    # the SoftLayer FMU itself, built for that mesh, in a child process as the benchmark runs it; it presses the
    # layer as the stepper does (the same motion from the same static start)
    folder = bench._build_fmus([100], tmp_path, lambda line: None)[100]
    row = bench._spawn("fmu", 100, 8, 1, folder)
    stepper = bench.run_worker("stepper", 100, 8)
    assert row["engine"] == "fmu" and row["ms_per_step"] > 0 and row["peak_rss_mb"] >= row["base_rss_mb"] > 0
    assert row["contact_nodes"] == stepper["contact_nodes"] and row["rounds_mean"] is None
    with pytest.raises(ValueError, match="the fmu engine needs the folder"):
        bench.run_worker("fmu", 100, 8)


@pytest.mark.slow
def test_main_prints_both_tables(capsys):
    assert bench.main(["--nx", "50", "100", "--steps", "4", "--stop-time", "0.05", "--blas-threads", "0",
                       "--repeats", "2"]) in (0, 1)
    out = capsys.readouterr().out
    assert "(1) scaling" in out and "(2) refinement" in out
    assert "run 2/2: stepper nx = 100" in out and "min-max" in out
    assert "reference    100" in out and "stepper      100" in out and "fmu          100" in out
    assert "built SoftLayer.fmu for nx = 50" in out
    assert "49.05 N defl. [mm]" in out
