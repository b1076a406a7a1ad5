"""`softroll table1` and `softroll calibrate` as a user runs them: output, JSON keys, figure, exit codes.

In the environment of ``softroll_env`` (tests/conftest.py): the session's FMUs and a cache of each test's own."""
import json

import pytest

from softroll.cli import main

pytestmark = pytest.mark.usefixtures("softroll_env")


def test_table1_json_and_figure(tmp_path, capsys):
    target = tmp_path / "t1.json"
    assert main(["table1", "--json", str(target), "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "exponent n" in printed and "98.10" in printed
    data = json.loads(target.read_text())
    assert set(data["parameters"]) >= {"radius_m", "width_m", "length_m", "thickness_m", "nx", "ny", "E_Pa", "nu",
                                       "density_kg_m3", "k_normal_N_per_m3"}
    assert len(data["rows"]) == 11
    for row in data["rows"]:
        assert set(row) >= {"force_N", "paper_mm", "model_mm", "rel_err", "contact_nodes", "contact_width_mm"}
    rel = [r["rel_err"] for r in data["rows"][1:]]
    assert data["max_rel_err"] == pytest.approx(max(abs(r) for r in rel))
    assert (tmp_path / "fig5_force_deformation.png").stat().st_size > 10_000


def test_json_to_stdout_prints_nothing_else(capsys, tmp_path):
    assert main(["table1", "--json", "-", "--out", str(tmp_path), "--set", "nx=50"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["parameters"]["nx"] == 50


@pytest.mark.parametrize("argv, message", [
    (["table1", "--radius", "-1"], "argument --radius: must be > 0 m, got '-1'"),
    (["table1", "--set", "poisson_ratio=0.7"], "poisson_ratio must be > -1 and < 0.5"),
    (["table1", "--set", "nu=0.3"], "--set expects NAME=VALUE"),
    (["calibrate", "--radius", "0"], "argument --radius: must be > 0 m, got '0'"),
])
def test_bad_input_exits_2_with_the_parameter_named(argv, message, capsys, tmp_path):
    try:
        code = main(argv + ["--json", str(tmp_path / "x.json")])
    except SystemExit as exit:                  # refused by the option's own parser
        code = exit.code
    assert code == 2
    assert message in capsys.readouterr().err
