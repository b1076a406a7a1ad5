"""The built FMUs: fmpy validation, units and descriptions, unique bundled names, incremental rebuilds."""
from __future__ import annotations

import re
import shutil
import zipfile
from xml.etree import ElementTree as ET

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from softroll import build
from softroll.fmus import FMUS

MODELS = ["Disc", "Controller", "SoftLayer"]


def _fmu(fmu_dir, model):
    path = fmu_dir / f"{model}.fmu"
    assert path.is_file(), f"{model}.fmu was not built"
    return path


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validate_finds_no_problem(fmu_dir, model):
    assert validate_fmu(str(_fmu(fmu_dir, model))) == []


@pytest.mark.parametrize("model", MODELS)
def test_every_variable_has_unit_and_description_ending_with_it(fmu_dir, model):
    md = read_model_description(str(_fmu(fmu_dir, model)))
    units = {u.name for u in md.unitDefinitions}
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.defaultExperiment.stepSize is not None and md.defaultExperiment.stopTime is not None
    for v in md.modelVariables:
        bracket = re.search(r"\[([^\]]+)\]$", v.description or "")
        assert bracket, f"{v.name}: description {v.description!r} does not end with [unit]"
        if v.type == "Real":
            assert v.unit in units and bracket.group(1) == v.unit, v.name
        if v.causality == "output":     # its value at initialisation follows from the parameters (and inputs)
            assert v.initial == "calculated" and v.start is None, v.name
    # every output is an initial unknown depending on every parameter and on the inputs it feeds through
    parameters = [v.name for v in md.modelVariables if v.causality == "parameter"]
    unknowns = {u.variable.name: [d.name for d in u.dependencies] for u in md.initialUnknowns}
    outputs = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert list(unknowns) == list(outputs) == [v.name for v in md.modelVariables if v.causality == "output"]
    for name, depends in outputs.items():
        assert sorted(unknowns[name]) == sorted(parameters + depends), name


@pytest.mark.parametrize("model", MODELS)
def test_every_bundled_module_comes_with_its_hash_checked_bytecode(fmu_dir, model):
    """Each Python source under resources/ has its bytecode for this interpreter beside it (PEP 552, validated by
    the source's hash, as extraction sets a new modification time), and nothing else is cached: a host loads the
    modules without compiling them, and a source edited in an extracted FMU is recompiled."""
    import importlib.util
    import sys
    with zipfile.ZipFile(_fmu(fmu_dir, model)) as fmu:
        names = fmu.namelist()
        sources = [n for n in names if n.startswith("resources/") and n.endswith(".py")]
        cached = {n for n in names if n.endswith(".pyc")}
        expected = {importlib.util.cache_from_source(n) for n in sources}
        assert sources and cached == expected
        assert all(n.endswith(f".{sys.implementation.cache_tag}.pyc") for n in cached)
        for source in sources:
            pyc = fmu.read(importlib.util.cache_from_source(source))
            assert pyc[:4] == importlib.util.MAGIC_NUMBER and int.from_bytes(pyc[4:8], "little") == 0b11, source
            assert pyc[8:16] == importlib.util.source_hash(fmu.read(source)), source


def test_an_fmu_built_for_another_case_declares_its_start_values(tmp_path):
    """build_all(config=...) builds the FMUs of that case: SoftLayer's surface arrays have its nx + 1 nodes and its
    start values are the case's; a folder so built is stale for Case 2 (the default)."""
    from dataclasses import replace
    from softroll.scenarios import RollConfig
    case = RollConfig(x0=0.1)
    case = replace(case, layer=replace(case.layer, nx=60))
    build.build_all(tmp_path, models=("SoftLayer",), log=None, config=case)
    md = read_model_description(str(tmp_path / "SoftLayer.fmu"))
    starts = {v.name: v.start for v in md.modelVariables}
    assert sum(name.startswith("surface.uy[") for name in starts) == 61
    assert int(starts["layer.nx"]) == 60 and float(starts["initial.x"]) == pytest.approx(0.1)
    assert build.is_stale(tmp_path)


def test_port_convention_names(fmu_dir):
    names = {m: {v.name: v.causality for v in read_model_description(str(_fmu(fmu_dir, m))).modelVariables}
             for m in ("Disc", "Controller")}
    disc_in = {"contact.F_x", "contact.F_y", "contact.tau", "actuator.F"}
    disc_out = {"contact.x", "contact.y", "contact.theta", "contact.v_x", "contact.v_y", "contact.omega",
                "actuator.x", "actuator.v", "p_x", "p_y", "L_z", "kinetic_energy"}
    assert {n for n, c in names["Disc"].items() if c == "input"} == disc_in
    assert {n for n, c in names["Disc"].items() if c == "output"} == disc_out
    assert {n for n, c in names["Controller"].items() if c == "input"} == {"actuator.x", "actuator.v"}
    assert {n for n, c in names["Controller"].items() if c == "output"} == {"actuator.F", "x_d", "v_d", "error"}


def _code_names(fmu) -> dict[str, dict[str, bytes]]:
    """Top-level Python modules/packages under resources/: name -> {path: content}."""
    found: dict[str, dict[str, bytes]] = {}
    with zipfile.ZipFile(fmu) as archive:
        for name in archive.namelist():
            parts = name.split("/")
            if parts[0] != "resources" or len(parts) < 2 or not name.endswith(".py"):
                continue
            top = parts[1][:-3] if len(parts) == 2 else parts[1]
            found.setdefault(top, {})[name] = archive.read(name)
    return found


def test_fmus_bundle_distinct_code_under_distinct_names(fmu_dir):
    fmus = sorted(fmu_dir.glob("*.fmu"))
    assert sorted(f.stem for f in fmus) == sorted(spec.model for spec in FMUS)
    codes = {fmu.stem: _code_names(fmu) for fmu in fmus}
    for spec in FMUS:               # exactly: pythonfmu, the slave and its bundle of softroll's code
        assert set(codes[spec.model]) == {"pythonfmu", spec.script[:-3], spec.bundle}
        inside = {path.split("/")[2] for path in codes[spec.model][spec.bundle]}
        assert inside == {"__init__.py", "schema.py", "fmu_src", spec.package}, inside
    for a in codes:
        for b in codes:
            if a < b:
                for name in set(codes[a]) & set(codes[b]):
                    assert codes[a][name] == codes[b][name], f"{a} and {b} bundle different code as {name}"


def test_osp_model_descriptions_beside_and_inside(fmu_dir):
    for fmu in sorted(fmu_dir.glob("*.fmu")):
        beside = fmu_dir / f"{fmu.stem}_OspModelDescription.xml"
        with zipfile.ZipFile(fmu) as archive:
            inside = archive.read("resources/OspModelDescription.xml")
        assert beside.read_bytes() == inside
        variables = {v.name for v in read_model_description(str(fmu)).modelVariables}
        refs = [e.get("ref") for e in ET.fromstring(inside).iter() if e.tag.endswith("Variable")]
        assert refs and set(refs) <= variables


def test_rebuilds_only_what_changed(fmu_dir, tmp_path):
    out = tmp_path / "fmu"
    shutil.copytree(fmu_dir, out)
    lines: list[str] = []
    assert not build.is_stale(out)
    build.build_all(out, log=lines.append)
    assert lines == []                                  # everything up to date
    manifest = (out / build.MANIFEST).read_text().replace('"Controller": "', '"Controller": "0')
    (out / build.MANIFEST).write_text(manifest)         # as if the controller sources had changed
    assert build.is_stale(out)
    build.build_all(out, log=lines.append)
    assert lines[0] == f"built {out / 'Controller.fmu'}"
    assert not any("Disc" in line or "SoftLayer" in line for line in lines)
    assert not build.is_stale(out)
