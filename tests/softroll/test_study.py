"""Parameter studies on Dask: the same table serially and on a real scheduler with two worker processes,
a stopped study rerunning only what is missing, a failing case recorded while the others complete."""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from softroll.study import MEASURES, Study, case_key, kelvin_voigt_resistance, run, study_cases
from softroll.scenarios import RollConfig

SHORT = {"stop_time": 0.2}
#: where a case's row may differ between hosts: not a result of the physics
WHERE = ("host", "wall_s")


def _results(table) -> list[dict]:
    return [{k: v for k, v in row.items() if k not in WHERE} for row in table.rows]


def test_a_grid_makes_every_combination_and_refuses_unknown_parameters():
    study = Study("grid", vary={"mass": (2.0, 5.0), "mu_static": (0.8, 1.0), "engine": ("reference", "cosim")},
                  fixed=SHORT)
    cases = study_cases(study)
    assert len(cases) == 8 and len({case_key(c, "v") for c in cases}) == 8
    assert all(c["stop_time"] == 0.2 for c in cases)
    with pytest.raises(ValueError, match="study parameter must be one of .* got 'mas'"):
        Study("bad", vary={"mas": (1.0,)})
    with pytest.raises(ValueError, match="lumped_mass must be true or false"):
        Study("bad", vary={"lumped_mass": ("maybe",)})
    with pytest.raises(ValueError, match="x0 \\+ travel must be"):       # every case a valid configuration
        Study("bad", vary={"travel": (0.1, 1.0)})


def test_study_file_round_trip(tmp_path):
    study = Study("file", cases=({"mass": 2.0}, {"mass": 5.0, "engine": "cosim"}), fixed=SHORT)
    path = tmp_path / "study.json"
    path.write_text(json.dumps(study.to_dict()))
    assert Study.load(path) == study
    for name in ("back.toml", "back.json"):
        assert Study.load(study.dump(tmp_path / name)) == study
    grid = Study("grid", vary={"duration": (0.5, 1.0), "lumped_mass": (True, False)}, fixed=SHORT)
    assert Study.load(grid.dump(tmp_path / "grid.toml")) == grid
    toml = tmp_path / "study.toml"
    toml.write_text('name = "file"\n[vary]\nduration = [0.5, 1.0]\n[fixed]\nstop_time = 0.2\n')
    assert study_cases(Study.load(toml)) == [{"stop_time": 0.2, "duration": 0.5}, {"stop_time": 0.2, "duration": 1.0}]


@pytest.mark.slow
def test_rolling_resistance_is_the_kelvin_voigt_thin_layer_estimate_within_20_percent(softroll_env, tmp_path):
    table = run(Study("speed", vary={"duration": (0.5, 1.0)}, fixed={"stop_time": 1.2}), cache=tmp_path)
    assert not table.failed
    for row in table.rows:
        assert row["rolling_resistance"] == pytest.approx(row["kelvin_voigt_resistance"], rel=0.2)
    fast, slow = table.rows
    assert fast["rolling_resistance"] > 1.5 * slow["rolling_resistance"]        # viscous: grows with the speed
    config = RollConfig()
    assert kelvin_voigt_resistance(config, 0.2) == pytest.approx(2 * kelvin_voigt_resistance(config, 0.1))


def test_a_stopped_study_reruns_only_the_missing_cases(softroll_env, tmp_path):
    study = Study("stop", vary={"mass": (2.0, 3.0, 4.0, 5.0)}, fixed=SHORT)

    def stop_after_two(done, total, failed):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(study, cache=tmp_path, progress=stop_after_two)
    assert len(list(tmp_path.glob("*.json"))) == 2
    table = run(study, cache=tmp_path)
    assert table.ran == 2 and len(table.rows) == 4 and not table.failed
    assert run(study, cache=tmp_path).ran == 0


@pytest.mark.slow
def test_a_failing_case_is_recorded_and_the_others_complete(softroll_env, tmp_path):
    study = Study("fail", cases=({"engine": "cosim", "algorithm": "jacobi", "cosim_step": 4e-3, "stop_time": 0.3},
                                 {"engine": "cosim", "stop_time": 0.2}, {"stop_time": 0.2}))
    table = run(study, cache=tmp_path)
    assert [bool(r["error"]) for r in table.rows] == [True, False, False]
    assert table.rows[0]["error"].startswith(("DivergenceError", "FmuCallError")) and "\n" not in table.rows[0]["error"]
    assert table.rows[1]["x_rel"] < 0.01 and math.isfinite(table.rows[2]["final_x"])
    paths = table.write(tmp_path / "out")
    assert f"failed: {table.rows[0]['error'].split(':')[0]}" in paths["md"].read_text()
    document = json.loads(paths["json"].read_text())           # strict JSON: no NaN
    assert document["rows"][0]["error"] and document["study"] == study.to_dict()
    header = paths["csv"].read_text().splitlines()[0]
    assert "rolling_resistance [N]" in header and "final_x [m]" in header
    assert {m.name for m in MEASURES} >= {"rolling_resistance", "dissipation_per_metre", "x_rel"}


@pytest.mark.slow
def test_a_cosimulation_study_over_meshes_runs_each_on_fmus_built_for_it(softroll_env, tmp_path, fmu_dir):
    """Co-simulated cases on two meshes: each runs on Case 2's FMUs built for its nx (layer.nx is structural), in
    the folder beside Case 2's, checked against the client's hashes for that nx; hashes for another nx refuse."""
    from softroll import build
    from softroll.study import _client_fmu_hashes, fmu_dir_for
    cases = ({"engine": "cosim", "nx": 60, "stop_time": 0.05}, {"engine": "cosim", "nx": 80, "stop_time": 0.05})
    table = run(Study("meshes", cases=cases), cache=tmp_path)
    assert [r["error"] for r in table.rows] == [None, None]
    assert all(r["x_rel"] < 0.05 for r in table.rows)
    hashes = _client_fmu_hashes(list(cases), [0, 1])
    assert sorted(hashes) == [60, 80] and hashes[60] != hashes[80] == build.source_hashes(80)
    assert fmu_dir_for(hashes, 60) == fmu_dir.with_name(f"{fmu_dir.name}-nx60")
    with pytest.raises(RuntimeError, match="differ from the client's"):
        fmu_dir_for({60: hashes[80]}, 60)
    with pytest.raises(RuntimeError, match="no FMU hashes for nx = 200"):
        fmu_dir_for(hashes)


@pytest.fixture
def cluster(tmp_path, fmu_dir):
    """A real scheduler and two single-threaded workers, each a process of its own, on localhost. The
    workers build the FMUs themselves (an empty FMU folder) and keep their own caches."""
    dask = shutil.which("dask") or str(Path(sys.executable).with_name("dask"))
    env = {**os.environ, "SOFTROLL_FMU_DIR": str(tmp_path / "worker_fmu"),
           "SOFTROLL_CACHE": str(tmp_path / "worker_cache")}
    scheduler_file = tmp_path / "scheduler.json"
    processes = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                   "--scheduler-file", str(scheduler_file)], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.time() + 60
        while not scheduler_file.is_file() and time.time() < deadline:
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        for _ in range(2):
            processes.append(subprocess.Popen([dask, "worker", address, "--nthreads", "1", "--nworkers", "1",
                                               "--no-dashboard", "--local-directory", str(tmp_path / "dask")],
                                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        yield address
    finally:
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            process.wait(timeout=30)


@pytest.mark.slow
def test_a_sweep_through_scheduler_on_a_real_cluster_equals_the_serial_study(cluster, softroll_env, tmp_path):
    from dask.distributed import Client

    from softroll.cli import main

    study = Study("cluster", vary={"engine": ("reference", "cosim"), "mass": (2.0, 5.0)}, fixed=SHORT)
    serial = run(study, cache=tmp_path / "serial")
    with Client(cluster, timeout=60) as client:
        client.wait_for_workers(2, timeout=60)
        pids = client.run(os.getpid)
    assert len(pids) == 2 and os.getpid() not in pids.values()
    out, summary = tmp_path / "sweep", tmp_path / "sweep.json"
    assert main(["sweep", "--name", "cluster", "--vary", "engine=reference,cosim", "--vary", "mass=2,5",
                 "--stop-time", "0.2", "--scheduler", cluster, "--out", str(out), "--json", str(summary),
                 "--quiet"]) == 0
    rows = json.loads(summary.read_text())["rows"]
    assert len(rows) == 4 and all(r["error"] is None for r in rows)
    assert [{k: v for k, v in r.items() if k not in WHERE} for r in rows] == _results(serial)
    assert (out / "cluster.csv").is_file() and (out / "cluster.md").is_file()


def test_a_study_is_counted_before_it_is_built_and_its_file_checked_entry_by_entry(tmp_path):
    from softroll.study import MAX_CASES, case_count

    grid = {"mass": tuple(range(1, 1001)), "duration": tuple(range(1, 1001))}
    assert case_count(grid) == 10**6 and case_count(cases=({"mass": 2.0},)) == 1
    with pytest.raises(ValueError, match=f"the study has 1,000,000 cases, more than max_cases = {MAX_CASES:,}"):
        Study("big", vary=grid)                                  # at once: none of them is built
    with pytest.raises(ValueError, match="more than max_cases = 3"):
        Study("small", vary={"mass": (2.0, 3.0), "duration": (0.5, 1.0)}, max_cases=3)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"name": "x", "cases": [{"mass": 5.0}, 7]}))
    with pytest.raises(ValueError, match=r"study file .*bad\.json: cases\[1\] must be a table of parameter = value, "
                                         r"got 7"):
        Study.load(path)
    with pytest.raises(ValueError, match=r"cases\[0\] must be a table"):
        Study("x", cases=(7,))
