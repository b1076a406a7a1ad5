"""Every Case 2 default is written once, in ``softroll.scenarios``: read back from each place it appears (the
built FMUs' start values, the SSP's component parameter sets, OspSystemStructure.xml, the CLI and the README),
it equals the value there. And the system files that carry them read back as the system that wrote them."""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from softroll.cosim import Experiment, GaussSeidelConfig, read_osp, read_ssp, read_ssv, simulate, write_ssp
from softroll.softlayer import ContactParameters, LayerParameters
from softroll.build import START_VALUES
from softroll.cli import build_parser
from softroll.convergence import DEFAULT_STEPS, STUDY_STOP_TIME
from softroll.fmus import (FMUS, OSP_FILE, SSP_FILE, case2_system, fmu_parameters, input_start_values, start_values,
                           write_osp_file)
from softroll.run_cosim import algorithm_for, energy_tolerance
from softroll.scenarios import (COSIM_STEP, DEFAULT_ALGORITHM, DISC_RADIUS, ENERGY_MAX_STEPS, ENERGY_TOLERANCE,
                                FMU_STEP, SWEEP_ORDER, RollConfig, SettleConfig, parameter_table)
from softroll.schema import specs

README = Path(__file__).resolve().parents[2] / "README.md"
CASE2 = RollConfig()
PARAMETERS = fmu_parameters(CASE2)
#: the Case 2 defaults the brief names, per FMU instance (each also checked against RollConfig directly)
NAMED = {
    "controller": {"trajectory.start": CASE2.x0, "trajectory.travel": CASE2.travel,
                   "trajectory.duration": CASE2.duration, "trajectory.t_start": CASE2.t_start,
                   "kp": CASE2.kp, "kd": CASE2.kd},
    "disc": {"mass": CASE2.disc.mass, "radius": CASE2.disc.radius, "gravity": CASE2.disc.gravity, "x0": CASE2.x0},
    "softlayer": {"initial.x": CASE2.x0, "initial.weight": CASE2.disc.weight, "disc_radius": CASE2.disc.radius,
              "solver.max_step": CASE2.step, "initial.equilibrium": True},
}


def _number(text: str) -> float | bool:
    """A start value or table cell as Python: 'true'/'false' as bool, else float."""
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    return float(lowered)


def test_the_named_defaults_are_the_scenarios():
    for instance, values in NAMED.items():
        for name, value in values.items():
            assert PARAMETERS[instance][name] == value, (instance, name)
    assert CASE2.disc.radius == DISC_RADIUS
    assert set(PARAMETERS) == {spec.instance for spec in FMUS}


# ---------------------------------------------------------------------------------------------- the FMUs
@pytest.mark.parametrize("spec", FMUS, ids=lambda s: s.model)
def test_fmu_start_values_are_the_case2_values(fmu_dir, spec):
    """Each parameter's and input's start value in the model description, and the start_values.json the
    slave reads them from, are :func:`softroll.fmus.start_values` of RollConfig()."""
    fmu = fmu_dir / f"{spec.model}.fmu"
    expected = start_values(CASE2, spec.instance)
    assert expected == {**PARAMETERS[spec.instance], **input_start_values(CASE2)[spec.instance]}
    with zipfile.ZipFile(fmu) as archive:
        bundled = json.loads(archive.read(f"resources/{START_VALUES}"))
    assert bundled["values"] == expected                               # exact: JSON keeps every digit
    assert bundled["experiment"] == {"start_time": 0.0, "stop_time": CASE2.stop_time, "step_size": FMU_STEP}
    md = read_model_description(str(fmu))
    declared = {v.name: v for v in md.modelVariables if v.causality in ("parameter", "input")}
    assert set(declared) == set(expected)                              # every parameter and input has one
    for name, value in expected.items():
        start = _number(declared[name].start)
        if isinstance(value, bool):
            assert start is value, name
        else:                                                          # pythonfmu writes 16 significant digits
            assert math.isclose(start, value, rel_tol=1e-15, abs_tol=0.0), (name, start, value)
    for name, value in NAMED[spec.instance].items():
        assert _number(declared[name].start) == pytest.approx(value, rel=1e-15), name
    experiment = md.defaultExperiment
    assert (float(experiment.stopTime), float(experiment.stepSize)) == (CASE2.stop_time, FMU_STEP)


def test_the_fmus_alone_run_case2_as_the_parameter_set_does(fmu_dir):
    """The FMUs with no parameter set at all run exactly as the Case 2 system that sets every parameter."""
    bound = case2_system(fmu_dir, CASE2)
    bare = case2_system(fmu_dir, CASE2)
    for name, component in bare.components.items():
        bare.components[name] = dataclasses.replace(component, parameters={})
    observe = ("disc.contact.x", "disc.contact.y", "disc.contact.theta", "softlayer.contact.F_y", "controller.actuator.F")
    experiment = Experiment(stop_time=0.05, observe=observe)
    runs = [simulate(system, GaussSeidelConfig(COSIM_STEP["gauss-seidel"], order=SWEEP_ORDER), experiment)
            for system in (bound, bare)]
    for name in observe:
        np.testing.assert_array_equal(runs[1][name], runs[0][name], err_msg=name)
    assert runs[0]["softlayer.contact.F_y"][0] == pytest.approx(CASE2.disc.weight, rel=1e-9)   # at rest, carried
    assert runs[0]["disc.contact.x"][-1] > CASE2.x0                                       # and moving off


# ---------------------------------------------------------------------------------------------- SSP and OSP
def test_ssp_component_parameter_sets_are_the_case2_values(fmu_dir, tmp_path):
    with zipfile.ZipFile(fmu_dir / SSP_FILE) as archive:
        archive.extractall(tmp_path / "ssp")
    for spec in FMUS:                     # each component's own resources/<instance>.ssv, read on its own ...
        assert read_ssv(tmp_path / "ssp" / "resources" / f"{spec.instance}.ssv") == PARAMETERS[spec.instance]
    system = read_ssp(fmu_dir / SSP_FILE, extract_dir=tmp_path / "read")   # ... and as the SSP binds them
    assert {name: dict(c.parameters) for name, c in system.components.items()} == PARAMETERS
    for instance, values in NAMED.items():
        for name, value in values.items():
            assert system.components[instance].parameters[name] == value, (instance, name)
    assert (system.experiment.stop_time, system.experiment.step_size) == (CASE2.stop_time, FMU_STEP)


def test_osp_initial_values_are_the_case2_values(fmu_dir):
    system = read_osp(fmu_dir / OSP_FILE)
    assert {name: dict(c.parameters) for name, c in system.components.items()} == PARAMETERS
    for instance, values in NAMED.items():
        for name, value in values.items():
            assert system.components[instance].parameters[name] == value, (instance, name)
    assert (system.experiment.stop_time, system.experiment.step_size) == (CASE2.stop_time, FMU_STEP)


def _described(system, fmu_names_only: bool = True) -> dict:
    """Components (FMU file, parameters), connections, bonds and experiment of a system, comparable."""
    return {"components": {name: (c.fmu.name if fmu_names_only else c.fmu, dict(c.parameters))
                           for name, c in system.components.items()},
            "connections": sorted(str(c) for c in system.connections),
            "bonds": {name: (str(b.effort), str(b.flow)) for name, b in system.bonds.items()},
            "experiment": system.experiment}


def test_ssp_round_trip_of_the_case2_system(fmu_dir, tmp_path):
    system = case2_system(fmu_dir, CASE2)
    path = write_ssp(system, tmp_path / "case2.ssp")
    back = read_ssp(path, extract_dir=tmp_path / "unpacked")
    assert _described(back) == _described(system)
    assert [str(c) for c in back.connections] == [str(c) for c in system.connections]   # in order, too
    assert list(back.bonds) == list(system.bonds) == ["contact_x", "contact_y", "contact_rz", "actuator"]
    for name, component in back.components.items():      # the archive carries the very FMUs
        assert component.fmu.read_bytes() == system.components[name].fmu.read_bytes()
    back.validate()
    assert _described(read_ssp(fmu_dir / SSP_FILE, extract_dir=tmp_path / "built")) == _described(system)


def test_osp_round_trip_of_the_case2_system(fmu_dir, tmp_path):
    system = case2_system(fmu_dir, CASE2)
    path = write_osp_file(system, tmp_path / OSP_FILE)
    back = read_osp(path)
    # the FMUs are referenced relative to the file and resolve to the same files
    assert {n: c.fmu.resolve() for n, c in back.components.items()} == {
        n: c.fmu.resolve() for n, c in system.components.items()}
    assert _described(back) == _described(system)
    back.validate()
    assert _described(read_osp(fmu_dir / OSP_FILE)) == _described(system)


# ---------------------------------------------------------------------------------------------- the CLI
def _subparser(name: str) -> argparse.ArgumentParser:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def _help(parser: argparse.ArgumentParser, option: str) -> str:
    return next(a.help for a in parser._actions if option in a.option_strings)


def test_cli_defaults_are_the_scenarios():
    roll = build_parser().parse_args(["roll"])
    assert (roll.x0, roll.travel, roll.move_time, roll.t_start, roll.mass, roll.kp, roll.kd, roll.stop_time) == (
        CASE2.x0, CASE2.travel, CASE2.duration, CASE2.t_start, CASE2.disc.mass, CASE2.kp, CASE2.kd, CASE2.stop_time)
    assert roll.radius == CASE2.disc.radius == DISC_RADIUS
    assert roll.algorithm == DEFAULT_ALGORITHM
    parser = _subparser("roll")
    for option, value in (("--x0", CASE2.x0), ("--travel", CASE2.travel), ("--move-time", CASE2.duration),
                          ("--mass", CASE2.disc.mass), ("--kp", CASE2.kp), ("--kd", CASE2.kd),
                          ("--stop-time", CASE2.stop_time), ("--radius", DISC_RADIUS)):
        assert _help(parser, option).endswith(f"(default {value:g})"), option
    assert _help(parser, "--algorithm").endswith(f"(default {DEFAULT_ALGORITHM})")
    settle = build_parser().parse_args(["settle"])
    assert (settle.weight, settle.duration, settle.step, settle.radius) == (
        SettleConfig().weight, SettleConfig().duration, SettleConfig().step, SettleConfig().radius)


def test_cli_help_states_the_steps_and_tolerances_the_runs_use():
    parser = _subparser("roll")
    step = _help(parser, "--step")
    assert f"(default {CASE2.step:g} / per algorithm: " in step
    for name, value in COSIM_STEP.items():
        assert f"{name} {value:g}" in step, name
    energy = algorithm_for("energy")
    assert energy.step_size == COSIM_STEP["energy"]
    # "its steps reach twice it" (or "N times it"): the largest step of the energy algorithm, in nominal steps
    reach = re.search(r"its steps reach (twice|(\d+) times) it", step)
    assert reach, step
    stated = 2 if reach.group(1) == "twice" else int(reach.group(2))
    assert stated == ENERGY_MAX_STEPS and energy.max_step_size == stated * energy.step_size
    found = re.search(r"\(default ([0-9.e+-]+) \(step / ([0-9.]+) ms\)\^2\)", _help(parser, "--tolerance"))
    assert found, _help(parser, "--tolerance")
    tol, at_ms = float(found.group(1)), float(found.group(2))
    assert (tol, at_ms * 1e-3) == (ENERGY_TOLERANCE, COSIM_STEP["energy"])
    assert energy_tolerance(at_ms * 1e-3) == energy.abs_tolerance == energy.rel_tolerance == tol
    iterative = re.search(r"iterative: relative convergence tolerance \(default ([0-9.e+-]+)\)",
                          _help(parser, "--tolerance"))
    assert iterative and float(iterative.group(1)) == algorithm_for("iterative").rel_tolerance
    convergence = _subparser("convergence")
    assert _help(convergence, "--stop-time").endswith(f"(default {STUDY_STOP_TIME:g})")
    steps = re.search(r"\(default ([0-9.e+,-]+)\)", _help(convergence, "--steps"))
    assert steps and tuple(float(h) for h in steps.group(1).split(",")) == DEFAULT_STEPS


# ---------------------------------------------------------------------------------------------- the README
TABLE_START, TABLE_END = ("<!-- parameter table: generated by softroll.scenarios.parameter_table -->\n",
                          "<!-- end of the parameter table -->")


def readme_parameters(text: str) -> dict[str, dict[str, str]]:
    """The README's parameter table (between its two markers) as name -> {column: cell}; a qualifier before
    the backticks is kept: ``disc `mass``` -> ``"disc mass"``."""
    assert TABLE_START in text and TABLE_END in text, "README.md has no generated parameter table"
    lines = text.split(TABLE_START, 1)[1].split(TABLE_END, 1)[0].strip().splitlines()
    header = [c.strip() for c in lines[0].strip().strip("|").split("|")]
    table: dict[str, dict[str, str]] = {}
    for line in lines[2:]:                              # after the header and its |---| separator
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        assert len(cells) == len(header), f"README row {line!r}: {len(cells)} cells, {len(header)} columns"
        table[re.sub(r"`([^`]+)`", r"\1", cells[0])] = dict(zip(header, cells))
    return table


def test_readme_parameter_table_is_the_schemas():
    """The README's table is what the schema generates, and its defaults are those of Case 2."""
    text = README.read_text(encoding="utf-8")
    assert text.split(TABLE_START, 1)[1].split(TABLE_END, 1)[0] == parameter_table(), \
        "README.md's parameter table differs from softroll.scenarios.parameter_table(): paste its output"
    table = readme_parameters(text)
    case2 = {"x0": CASE2.x0, "travel": CASE2.travel, "duration": CASE2.duration, "disc mass": CASE2.disc.mass,
             "kp": CASE2.kp, "kd": CASE2.kd, "step": CASE2.step, "stop_time": CASE2.stop_time,
             "disc radius": DISC_RADIUS}
    for params in (LayerParameters(), ContactParameters()):
        case2.update({f.name: getattr(params, f.name) for f in dataclasses.fields(params)})
    for name, value in case2.items():
        assert name in table, name
        assert _number(table[name]["default"]) == pytest.approx(value, rel=1e-12), (name, table[name], value)
    for name, spec in specs(LayerParameters).items():
        assert table[name]["unit"] == spec.unit and table[name]["allowed"] == spec.allowed(), name


def test_readme_table_parser_reads_the_generated_rows():
    text = (f"before\n{TABLE_START}| parameter | default | unit |\n|---|---|---|\n| `x0` | 0.075 | m |\n"
            f"| disc `mass` | 5 | kg |\n{TABLE_END}\n| `y` | 1 | m |\n")
    assert readme_parameters(text) == {"x0": {"parameter": "`x0`", "default": "0.075", "unit": "m"},
                                       "disc mass": {"parameter": "disc `mass`", "default": "5", "unit": "kg"}}
