"""The co-simulation commands of the CLI: ``roll --engine cosim``, ``convergence`` and the ``demo`` main job.

They run on the session's FMUs ($SOFTROLL_FMU_DIR, never the repository's dist/) with the reference cached in
a folder of each test's own ($SOFTROLL_CACHE): the ``softroll_env`` fixture of tests/conftest.py.
"""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from softroll.cli import main
from softroll.compare import ABSOLUTE_KEYS, ERROR_KEYS
from softroll.convergence import convergence_study, observed_order, write_report
from softroll.run_cosim import algorithm_for, energy_tolerance
from softroll.scenarios import RollConfig

SHORT_ARGS = ["--stop-time", "0.2", "--no-animation", "--quiet"]

pytestmark = pytest.mark.usefixtures("softroll_env")


@pytest.mark.slow
def test_roll_cosim_writes_what_the_reference_writes_plus_the_comparison(tmp_path, capsys):
    ref_json, cosim_json = tmp_path / "reference.json", tmp_path / "cosim.json"
    assert main(["roll", "--engine", "reference", "--out", str(tmp_path), "--json", str(ref_json)] + SHORT_ARGS) == 0
    assert main(["roll", "--engine", "cosim", "--algorithm", "energy", "--out", str(tmp_path),
                 "--json", str(cosim_json)] + SHORT_ARGS) == 0
    reference, cosim = json.loads(ref_json.read_text()), json.loads(cosim_json.read_text())
    added = {"macro_step_s", "macro_steps", "rejected_steps", "bonds", "vs_reference"}
    assert set(reference) <= set(cosim) and added <= set(cosim) - set(reference)
    assert cosim["engine"] == "cosim" and cosim["algorithm"] == "energy"
    assert [b["name"] for b in cosim["bonds"]] == ["contact_x", "contact_y", "contact_rz", "actuator"]
    assert all(set(b) == {"name", "energy_J", "residual_J"} for b in cosim["bonds"])
    assert set(cosim["vs_reference"]) == set(ERROR_KEYS + ABSOLUTE_KEYS)
    assert 0 < cosim["vs_reference"]["x_rel"] < 0.005 and cosim["vs_reference"]["sinkage_rel"] < 0.02
    assert cosim["macro_steps"] * cosim["macro_step_s"] == pytest.approx(0.2, rel=1e-9)
    assert not cosim["reference"]["cached"]              # `--engine reference` runs it; the co-simulation caches it
    assert main(["roll", "--engine", "cosim", "--out", str(tmp_path / "again"), "--json", str(cosim_json)]
                + SHORT_ARGS) == 0
    again = json.loads(cosim_json.read_text())
    assert again["algorithm"] == "gauss-seidel" and again["reference"]["cached"]
    assert again["vs_reference"]["x_rel"] < 0.005
    for name in ("roll_cosim_series.csv", "roll_cosim_fig6_momentum.png", "roll_cosim_fig7_snapshots.png",
                 "roll_cosim_energy_vs_reference.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert "against the reference: x" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--step=-1e-3"], "step must be > 0 s"),
    (["--algorithm", "jacobi", "--tolerance", "1e-5"], "tolerance applies to 'energy', 'iterative' and 'interface-jacobian' only"),
    (["--algorithm", "energy", "--tolerance=-1"], "abs_tolerance [J] and rel_tolerance must be >= 0"),
])
def test_roll_cosim_bad_input_exits_2_with_the_parameter_named(argv, message, tmp_path, capsys, softroll_env):
    assert main(["roll", "--engine", "cosim", "--out", str(tmp_path)] + argv + SHORT_ARGS) == 2
    assert message in capsys.readouterr().err
    assert not softroll_env.exists()                     # refused before the reference ran


def fit_round_off(h, slope: float, intercept: float) -> float:
    """Round-off bound of a least-squares fit log(e) = slope log(h) + intercept (LAPACK, through np.polyfit): the
    solve, and the logs' own ulps, each move it by up to cond([log h, 1]) eps |(slope, intercept)|."""
    return 2 * np.linalg.cond(np.vander(np.log(h), 2)) * np.finfo(float).eps * np.hypot(slope, intercept)


def test_observed_order_is_the_log_log_slope_of_the_valid_points():
    h = np.array([4e-3, 2e-3, 1e-3, 5e-4])
    assert observed_order(h, 3.0 * h**1.5) == pytest.approx(1.5, abs=fit_round_off(h, 1.5, np.log(3.0)))
    assert observed_order(np.append(h, 2.5e-4), np.append(2.0 * h, np.nan)) == pytest.approx(
        1.0, abs=fit_round_off(h, 1.0, np.log(2.0)))
    assert np.isnan(observed_order([1e-3, 5e-4], [1e-5, 0.0]))


def test_the_energy_algorithms_nominal_step_sets_its_steps_and_tolerance():
    config = algorithm_for("energy", 2e-3)
    # README, CLI help: the first step is the nominal one, the largest twice it
    assert config.step_size == 2e-3 and config.max_step_size == pytest.approx(4e-3)
    assert energy_tolerance(1e-3) == pytest.approx(1e-5)  # README, CLI help: 1e-5 at 1 ms ...
    assert config.abs_tolerance == config.rel_tolerance == pytest.approx(4e-5)   # ... times (h / 1 ms)^2
    assert algorithm_for("energy", 2e-3, 3e-6).abs_tolerance == 3e-6


@pytest.mark.slow
def test_energy_steps_halve_with_the_nominal_step_and_x_converges_at_first_order(tmp_path):
    # the start of Case 2's move (0.3 s); the whole study (1.2 s, every algorithm) is `softroll convergence`
    config = RollConfig(stop_time=0.3, snapshot_times=(0.0,), frame_interval=0)
    study = convergence_study(config, ("energy",), steps=(2e-3, 1e-3, 5e-4), cache_dir=tmp_path / "cache")
    runs = study["runs"]
    assert [r["tolerance"] for r in runs] == [energy_tolerance(h) for h in (2e-3, 1e-3, 5e-4)]
    mean = np.array([r["macro_step_s"] for r in runs])
    np.testing.assert_allclose(mean[:-1] / mean[1:], 2.0, rtol=0.05)     # the step profile scales with h
    assert all(not r["failed"] and not r["unstable"] for r in runs)
    assert study["order"]["energy"] >= 0.9, runs
    paths = write_report(study, tmp_path / "report")
    table = paths["md"].read_text()
    assert "| energy | 1 ms, tol 1e-05 |" in table and f"energy {study['order']['energy']:.2f}" in table
    assert json.loads(paths["json"].read_text())["order"]["energy"] == pytest.approx(study["order"]["energy"])
    assert paths["png"].stat().st_size > 0


@pytest.mark.slow
def test_convergence_command_writes_plot_table_and_json(tmp_path, capsys):
    out, target = tmp_path / "study", tmp_path / "study.json"
    assert main(["convergence", "--algorithms", "gauss-seidel,energy", "--steps", "2e-3,1e-3", "--stop-time", "0.05",
                 "--out", str(out), "--json", str(target), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "Observed order of x_rel" in printed and "| gauss-seidel | 2 ms |" in printed
    assert "mean h" not in printed                       # --quiet: no line per run
    study = json.loads(target.read_text())
    assert [(r["algorithm"], r["step_s"]) for r in study["runs"]] == [
        ("gauss-seidel", 2e-3), ("gauss-seidel", 1e-3), ("energy", 2e-3), ("energy", 1e-3)]
    assert set(study["order"]) == {"gauss-seidel", "energy"}
    assert all((out / name).stat().st_size > 0 for name in ("convergence.png", "convergence.md", "convergence.json"))


@pytest.mark.slow
def test_convergence_exits_1_when_an_algorithm_has_no_stable_runs_to_fit(tmp_path, capsys):
    # Jacobi goes unstable from 2 ms on (README): the study reports the runs, and draws them, but has no order.
    # A diverging run is stopped (cosim's DivergenceError, or the layer FMU refuses the step past the
    # small-strain range: FmuCallError of softlayer's ExcessiveIndentationError) or left unstable: a data point either way
    target = tmp_path / "study.json"
    assert main(["convergence", "--algorithms", "jacobi", "--steps", "4e-3,3e-3", "--stop-time", "0.3",
                 "--out", str(tmp_path), "--json", str(target), "--quiet"]) == 1
    captured = capsys.readouterr()
    runs = json.loads(target.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))["runs"]
    assert runs[0]["failed"] and all(r["unstable"] for r in runs)
    for run, step in zip(runs, ("4 ms", "3 ms")):
        assert f"| jacobi {'failed' if run['failed'] else 'unstable'} | {step} |" in captured.out
        assert not run["failed"] or run["failed"].startswith(("DivergenceError", "FmuCallError"))
    assert "no observed order for jacobi (fewer than two stable runs)" in captured.err
    assert (tmp_path / "convergence.png").stat().st_size > 0


@pytest.mark.parametrize("argv, message", [
    (["--steps", "1e-3,5e-4", "--tolerances", "1e-5"], "tolerances needs one value per step (2), got 1"),
    (["--steps", "1e-3"], "steps needs >= 2 values"),
    (["--algorithms", "jacobi,newton"], "algorithms must be among jacobi, gauss-seidel, energy, iterative"),
    (["--algorithms", "jacobi", "--steps", "1e-3,5e-4", "--tolerances", "1e-5,1e-6"],
     "tolerances apply to the energy algorithm only"),
])
def test_convergence_bad_input_exits_2(argv, message, tmp_path, capsys):
    assert main(["convergence", "--out", str(tmp_path)] + argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_demo_writes_the_report_folder_and_prints_the_summary(tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["demo", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "exponent n (F ~ delta^n)" in printed and "against the reference: x" in printed
    summary = json.loads((out / "summary.json").read_text())
    case2 = summary["case2"]
    assert case2["engine"] == "cosim" and case2["duration_s"] == 2.0
    for key, limit in {"x_rel": 0.005, "sinkage_rel": 0.02, "Lz_rel": 0.02, "contact_wrench_rel": 0.01, "contact_wrench_mean_rel": 0.001, "normal_force_rel": 0.07}.items():
        assert case2["vs_reference"][key] <= limit, (key, case2["vs_reference"])
    markdown = (out / "README.md").read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", markdown)
    assert {"fig5_force_deformation.png", "roll_cosim_fig7_snapshots.png"} <= set(images)
    for image in images:
        assert (out / image).stat().st_size > 0, image
    assert (out / "roll_cosim_series.csv").is_file() and (out / "roll_cosim.gif").is_file()
