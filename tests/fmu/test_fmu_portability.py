"""The FMUs in other FMI tools: honest initial values, system files libcosim and fmpy read, the recommended
step, the refused impossible pose and the documentation page inside each FMU."""
from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description

from softroll.cosim import read_osp, read_ssp
from fmu_helpers import DISCARD, ERROR, OK
from softroll.softlayer.dynamics import MAX_INDENTATION
from softroll.fmus import FMUS, OSP_FILE, SSP_FILE, fmu_parameters
from softroll.scenarios import FMU_STEP, RollConfig

MODELS = [spec.model for spec in FMUS]
WEIGHT = RollConfig().disc.weight


@pytest.mark.parametrize("model", MODELS)
def test_outputs_are_calculated_and_initial_unknowns_list_them(fmu_dir, model):
    md = read_model_description(str(fmu_dir / f"{model}.fmu"))
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    index = {v.name: i for i, v in enumerate(md.modelVariables, start=1)}
    parameters = {index[v.name] for v in md.modelVariables if v.causality == "parameter"}
    initial = {md.modelVariables.index(u.variable) + 1: u for u in md.initialUnknowns}
    assert outputs and set(initial) == {index[v.name] for v in outputs}
    for v in outputs:
        assert v.initial == "calculated" and v.start is None, v.name
        depends = {index[d.name] for d in initial[index[v.name]].dependencies}
        assert parameters <= depends, v.name          # the initialisation reads the parameters


@pytest.mark.parametrize("model", MODELS)
def test_no_exact_output_has_a_false_start_after_initialisation(open_slave, model):
    slave = open_slave(model)
    slave.initialize()                                # the FMU's start values are the Case 2 set
    exact = [v for v in slave.md.modelVariables if v.causality == "output" and v.initial == "exact"]
    for v in exact:
        assert math.isclose(slave.get(v.name)[0], float(v.start), rel_tol=1e-12, abs_tol=1e-15), v.name
    if model == "SoftLayer":                          # the equilibrium is computed at initialisation
        assert slave.get("contact.F_y")[0] == pytest.approx(WEIGHT, rel=1e-9)


@pytest.mark.parametrize("model", MODELS)
def test_default_experiment_is_the_recommended_step(fmu_dir, model):
    assert read_model_description(str(fmu_dir / f"{model}.fmu")).defaultExperiment.stepSize == repr(FMU_STEP)


def test_system_files_bind_the_case2_parameters_on_each_component(fmu_dir, tmp_path):
    expected = fmu_parameters(RollConfig())
    osp = read_osp(fmu_dir / OSP_FILE)
    ssp = read_ssp(fmu_dir / SSP_FILE, tmp_path)
    assert osp.experiment.step_size == FMU_STEP and ssp.experiment.step_size == FMU_STEP
    with zipfile.ZipFile(fmu_dir / SSP_FILE) as archive:
        ssd = archive.read("SystemStructure.ssd").decode()
    assert "<ssd:System" in ssd and ssd.index("ParameterBinding") > ssd.index("<ssd:Component")
    for system in (osp, ssp):
        for instance, values in expected.items():
            assert system.components[instance].parameters == pytest.approx(values), instance


def _libcosim_first_force(execution) -> float:
    from libcosimpy.CosimObserver import CosimObserver

    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    ref = {v.name.decode(): v.reference for v in execution.slave_variables(index["softlayer"])}["contact.F_y"]
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    assert execution.simulate_until(int(round(FMU_STEP * 1e9)))
    return observer.last_real_values(index["softlayer"], [ref])[0]


@pytest.mark.parametrize("source", ["ssp", "osp"])
def test_libcosim_starts_at_the_equilibrium_from_either_system_file(fmu_dir, source):
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    if source == "ssp":
        execution = CosimExecution.from_ssp_file(str(fmu_dir / SSP_FILE), step_size=int(round(FMU_STEP * 1e9)))
    else:
        execution = CosimExecution.from_osp_config_file(str(fmu_dir / OSP_FILE))
    assert _libcosim_first_force(execution) == pytest.approx(WEIGHT, rel=0.01)


@pytest.mark.parametrize("depth_fraction", [MAX_INDENTATION * 1.2, 11.0])
def test_layer_refuses_a_pose_beyond_the_small_strain_range(open_slave, depth_fraction):
    slave = open_slave("SoftLayer")
    slave.initialize()
    layer = RollConfig().layer
    y = layer.thickness + RollConfig().disc.radius - depth_fraction * layer.thickness
    slave.set_many({"contact.y": y})
    status = slave.step(FMU_STEP)
    assert status in (DISCARD, ERROR)
    assert any("indents the layer surface" in m and "small-strain" in m for m in slave.errors()), slave.logs
    forces = slave.get("contact.F_x", "contact.F_y", "contact.tau")
    assert np.all(np.abs(forces) < 2 * WEIGHT)          # never thousands of newtons


def test_layer_accepts_the_case2_start_pose(open_slave):
    slave = open_slave("SoftLayer")
    slave.initialize()
    assert slave.step(FMU_STEP) == OK
    assert slave.get("contact.F_y")[0] == pytest.approx(WEIGHT, rel=1e-3)


def test_fmpy_simulate_ssp_starts_every_input_at_zero_and_the_layer_refuses_it(fmu_dir, capfd, caplog):
    """fmpy's simulate_ssp sets every connector to 0 before the first step (it ignores the start values),
    so the layer sees the disc at (0, 0), 50 mm deep in a 5 mm layer: it refuses the step, with the cause
    in the FMI log, instead of answering thousands of newtons."""
    from fmpy.fmi1 import FMICallException
    from fmpy.ssp.simulation import simulate_ssp

    with pytest.raises(FMICallException, match="fmi2DoStep"):
        simulate_ssp(str(fmu_dir / SSP_FILE), stop_time=10 * FMU_STEP, step_size=FMU_STEP)
    # fmpy prints the FMI log, or hands it to a logger proxy installed earlier in the process
    log = capfd.readouterr().out + caplog.text
    assert "layer: do_step failed at t = 0 s" in log and "x = 0 m, y = 0 m indents the layer surface" in log


@pytest.mark.parametrize("model", MODELS)
def test_each_fmu_carries_its_documentation_page(fmu_dir, model):
    with zipfile.ZipFile(fmu_dir / f"{model}.fmu") as archive:
        page = archive.read("documentation/index.html").decode()
    md = read_model_description(str(fmu_dir / f"{model}.fmu"))
    for v in md.modelVariables:
        if v.causality in ("input", "output", "parameter"):
            assert f"<code>{v.name}</code>" in page, v.name
    for text in ("Power ports", "Allowed parameter ranges", "numpy", "scipy", "How to run it"):
        assert text in page


def test_without_a_compiler_the_fmu_keeps_pythonfmus_binary_with_a_one_line_warning(fmu_dir, tmp_path,
                                                                                    monkeypatch):
    from softroll.fmu_src import native

    fmu = tmp_path / "Disc.fmu"
    fmu.write_bytes((fmu_dir / "Disc.fmu").read_bytes())
    before = fmu.read_bytes()
    monkeypatch.setattr(native, "find_compiler", lambda: None)
    with pytest.warns(RuntimeWarning, match="no C compiler") as caught:
        assert native.install(fmu) is False
    assert len(caught) == 1 and "\n" not in str(caught[0].message)
    assert fmu.read_bytes() == before


# ---------------------------------------------------------------------------- what OMSimulator needs of the SSP
def test_no_component_name_is_a_segment_of_its_own_variables(fmu_dir):
    """OMSimulator's SSP import drops a path segment equal to the component's name: the instance 'layer' with
    variables 'layer.length' became 'Unknown signal "model.root.layer.length"'. No instance may be one."""
    for spec in FMUS:
        md = read_model_description(str(fmu_dir / f"{spec.model}.fmu"))
        clashes = [v.name for v in md.modelVariables if spec.instance in v.name.split(".")]
        assert clashes == [], (spec.instance, clashes[:3])


def test_the_systems_first_annotation_is_omsimulators_fixed_step_master(fmu_dir):
    """OMSimulator's CLI needs its oms:SimulationInformation as the system's first annotation (else
    '[NewSystem] internal error', then SIGABRT); its step is the recommended FMU step."""
    import xml.etree.ElementTree as ET
    with zipfile.ZipFile(fmu_dir / SSP_FILE) as archive:
        root = ET.fromstring(archive.read("SystemStructure.ssd"))
    ssd = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
    ssc = "{http://ssp-standard.org/SSP1/SystemStructureCommon}"
    oms = "{https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd}"
    annotations = root.find(f"{ssd}System/{ssd}Annotations").findall(f"{ssc}Annotation")
    assert [a.get("type") for a in annotations] == ["org.openmodelica", "org.softroll.powerbonds"]
    master = annotations[0].find(f"{oms}Annotations/{oms}SimulationInformation/{oms}FixedStepMaster")
    assert master is not None and float(master.get("stepSize")) == FMU_STEP
