"""System building and checking, SSP / OSP reading and writing, and the FMU choke point's typed errors."""
import logging
import zipfile

import pytest

from softroll.cosim import (
    CausalityError,
    DefaultExperiment,
    Experiment,
    FmuCallError,
    FmuInstance,
    GroupConnection,
    JacobiConfig,
    System,
    SystemDefinitionError,
    UnitMismatchError,
    port,
    read_osp,
    read_osp_model_description,
    read_ssp,
    read_ssv,
    simulate,
    write_osp,
    write_osp_model_description,
    write_ssp,
)
from fmus.oscillators import oscillator, two_body


def test_valid_systems_pass(fmus):
    oscillator(fmus).validate()
    two_body(fmus).validate()


def test_both_flow_bond_is_refused_as_derivative_causality(fmus):
    # a body imposing its velocity on kinematically driven nodes that impose their velocity back
    s = System()
    s.add_component("body", fmus["KinematicNode"])
    s.add_component("nodes", fmus["KinematicNode"])
    s.add_bond("contact", effort=("nodes.v", "body.v_in"), flow=("body.v", "nodes.v_in"))
    with pytest.raises(CausalityError, match="derivative causality") as info:
        s.validate()
    assert "both sides impose flow" in str(info.value) and "'contact'" in str(info.value)
    with pytest.raises(CausalityError, match="derivative causality"):  # refused before any FMU is loaded
        simulate(s, JacobiConfig(1e-3), Experiment(stop_time=1e-2))


def test_swapped_effort_and_flow_is_refused(fmus):
    s = System()
    s.add_component("mass", fmus["PointMass"])
    s.add_component("spring", fmus["SpringDamper"])
    s.add_bond("a", effort=("mass.v", "spring.v_a"), flow=("spring.F_a", "mass.F"))
    with pytest.raises(CausalityError, match="swapped"):
        s.validate()


def test_unit_mismatch_is_refused(fmus):
    s = System()
    s.add_component("mass", fmus["PointMass"])
    s.add_component("spring", fmus["SpringDamper"])
    s.connect("mass.x", "spring.v_a")  # m -> m/s
    with pytest.raises(UnitMismatchError, match=r"mass\.x is in 'm' but spring\.v_a is in 'm/s'"):
        s.validate()


@pytest.mark.parametrize("source, target, message", [
    ("mass.F", "spring.v_a", "expected 'output'"),        # input as source
    ("spring.F_a", "mass.v", "expected 'input'"),         # output as target
    ("mass.nothing", "spring.v_a", "has no variable 'nothing'"),
    ("ghost.v", "spring.v_a", "unknown component 'ghost'"),
])
def test_bad_connections_are_refused(fmus, source, target, message):
    s = System()
    s.add_component("mass", fmus["PointMass"])
    s.add_component("spring", fmus["SpringDamper"])
    s.connect(source, target)
    with pytest.raises(SystemDefinitionError, match=message):
        s.validate()


def test_input_fed_twice_and_bad_parameter_are_refused(fmus):
    s = two_body(fmus)
    s.connect("mass2.v", "spring.v_a")
    with pytest.raises(CausalityError, match="fed twice"):
        s.validate()
    s = oscillator(fmus)
    s.set_parameter("mass", "mass", 1.0)  # no such variable
    with pytest.raises(SystemDefinitionError, match="has no variable 'mass'"):
        s.validate()
    with pytest.raises(ValueError, match="contain no '.'"):
        System().add_component("a.b", fmus["PointMass"])


def test_fmu_error_names_instance_call_and_time(fmus, caplog):
    s = oscillator(fmus)
    s.set_parameter("mass", "m", 0.0)  # the FMU divides by zero in its first step and logs why
    with caplog.at_level(logging.ERROR, logger="cosim.fmu"):
        with pytest.raises(FmuCallError) as info:
            simulate(s, JacobiConfig(0.25), Experiment(stop_time=1.0))
    err = info.value
    assert (err.instance, err.call, err.time, err.status) == ("mass", "fmi2DoStep", 0.0, 2)  # 2: discard
    assert "ZeroDivisionError" in str(err) and "'mass'" in str(err)
    assert any("ZeroDivisionError" in r.getMessage() for r in caplog.records)  # FMU log forwarded


def test_fmu_calls_are_logged_at_debug_level(fmus, caplog):
    with caplog.at_level(logging.DEBUG, logger="cosim.fmu"):
        with FmuInstance(fmus["PointMass"], "probe") as fmu:
            refs = fmu.real_refs(["x", "v"])
            fmu.setup_experiment(0.0)
            fmu.enter_initialization_mode()
            fmu.exit_initialization_mode()
            fmu.do_step(0.0, 0.5)
            assert list(fmu.get(refs)) == [0.0, 0.0]
    calls = " ".join(r.getMessage() for r in caplog.records)
    for call in ("fmi2Instantiate", "fmi2ExitInitializationMode", "fmi2DoStep", "fmi2GetReal"):
        assert call in calls


SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="osc"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssd:System name="oscillator">
    <ssd:ParameterBindings>
      <ssd:ParameterBinding source="resources/system.ssv"/>
    </ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="mass" source="{mass}" type="application/x-fmu-sharedlibrary">
        <ssd:Connectors>
          <ssd:Connector name="F" kind="input"/><ssd:Connector name="v" kind="output"/>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding prefix="mass.">
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="inline">
                <ssv:Parameters>
                  <ssv:Parameter name="mass.m"><ssv:Real value="2.5"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="spring" source="{spring}"/>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="spring" startConnector="F_a" endElement="mass" endConnector="F"/>
      <ssd:Connection startElement="spring" startConnector="v_a" endElement="mass" endConnector="v"/>
    </ssd:Connections>
    <ssd:Annotations>
      <ssc:Annotation type="org.softroll.powerbonds">
        <sr:PowerBonds xmlns:sr="urn:softroll:powerbonds:1">
          <sr:Bond name="a">
            <sr:Effort element="spring" connector="F_a"/>
            <sr:Flow element="mass" connector="v"/>
          </sr:Bond>
        </sr:PowerBonds>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="2.0"/>
</ssd:SystemStructureDescription>
"""
SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet version="1.0" name="system" xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssv:Parameters>
    <ssv:Parameter name="mass.x0"><ssv:Real value="0.1" unit="m"/></ssv:Parameter>
    <ssv:Parameter name="spring.k"><ssv:Real value="100"/></ssv:Parameter>
    <ssv:Parameter name="spring.s0"><ssv:Real value="0.1"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def check_ssp_system(system):
    assert list(system.components) == ["mass", "spring"]
    assert system.components["mass"].parameters == {"m": 2.5, "x0": 0.1}
    assert system.components["spring"].parameters == {"k": 100.0, "s0": 0.1}
    # the connection written input-first is oriented output -> input by the connector kinds
    assert [str(c) for c in system.connections] == ["spring.F_a -> mass.F", "mass.v -> spring.v_a"]
    bond = system.bonds["a"]
    assert (bond.effort_side, bond.flow_side) == ("spring", "mass")
    assert system.experiment.stop_time == 2.0
    system.validate()


def test_read_ssd_with_ssv_and_power_bonds(fmus, tmp_path):
    (tmp_path / "resources").mkdir()
    (tmp_path / "resources" / "system.ssv").write_text(SSV)
    ssd = tmp_path / "SystemStructure.ssd"
    ssd.write_text(SSD.format(mass=fmus["PointMass"].as_uri(), spring=fmus["SpringDamper"].as_uri()))
    check_ssp_system(read_ssp(ssd))


def test_read_ssp_archive(fmus, tmp_path):
    archive = tmp_path / "osc.ssp"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("SystemStructure.ssd", SSD.format(mass="resources/PointMass.fmu",
                                                     spring="resources/SpringDamper.fmu"))
        z.writestr("resources/system.ssv", SSV)
        z.write(fmus["PointMass"], "resources/PointMass.fmu")
        z.write(fmus["SpringDamper"], "resources/SpringDamper.fmu")
    system = read_ssp(archive, extract_dir=tmp_path / "unpacked")
    assert system.components["mass"].fmu == tmp_path / "unpacked" / "resources" / "PointMass.fmu"
    check_ssp_system(system)


def test_read_osp_bond_from_powerbond_pair_and_group_names(fmus, tmp_path):
    """VariableConnections sharing a ``powerBond`` form a bond; equal group names name a group bond."""
    (tmp_path / "PointMass_OspModelDescription.xml").write_text(
        '<OspModelDescription xmlns="https://open-simulation-platform.com/OspModelDescription/1.0.0" version="1.0">'
        '<VariableGroups><LinearMechanicalPort name="end_b"><Force name="f"><Variable ref="F"/></Force>'
        '<LinearVelocity name="v"><Variable ref="v"/></LinearVelocity></LinearMechanicalPort>'
        '</VariableGroups></OspModelDescription>')
    (tmp_path / "SpringDamper_OspModelDescription.xml").write_text(
        '<OspModelDescription version="1.0"><VariableGroups><LinearMechanicalPort name="end_b">'
        '<Force name="fb"><Variable ref="F_b"/></Force><LinearVelocity name="vb"><Variable ref="v_b"/>'
        '</LinearVelocity></LinearMechanicalPort></VariableGroups></OspModelDescription>')
    (tmp_path / "OspSystemStructure.xml").write_text(f"""
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
  <BaseStepSize>0.001</BaseStepSize>
  <Simulators>
    <Simulator name="mass1" source="{fmus['PointMass']}"><InitialValues>
      <InitialValue variable="x0"><Real value="0.2"/></InitialValue></InitialValues></Simulator>
    <Simulator name="mass2" source="{fmus['PointMass']}"/>
    <Simulator name="spring" source="{fmus['SpringDamper']}"/>
  </Simulators>
  <Connections>
    <VariableConnection powerBond="left"><Variable simulator="mass1" name="F"/><Variable simulator="spring" name="F_a"/></VariableConnection>
    <VariableConnection powerBond="left"><Variable simulator="spring" name="v_a"/><Variable simulator="mass1" name="v"/></VariableConnection>
    <VariableGroupConnection><VariableGroup simulator="spring" name="end_b"/><VariableGroup simulator="mass2" name="end_b"/></VariableGroupConnection>
  </Connections>
</OspSystemStructure>""")
    system = read_osp(tmp_path)
    assert system.components["mass1"].parameters == {"x0": 0.2}
    assert set(system.bonds) == {"left", "end_b"}
    assert str(system.bonds["left"].effort) == "spring.F_a -> mass1.F"
    assert str(system.bonds["end_b"].flow) == "mass2.v -> spring.v_b"
    system.validate()


def _described(system):
    return ({n: (c.fmu.name, dict(c.parameters)) for n, c in system.components.items()},
            sorted(str(c) for c in system.connections),
            {n: (str(b.effort), str(b.flow)) for n, b in system.bonds.items()}, system.experiment)


def test_write_ssp_then_read_ssp_gives_the_same_system(fmus, tmp_path):
    system = oscillator(fmus)
    system.set_parameter("spring", "k", 250)              # an Integer value stays an Integer
    system.experiment = DefaultExperiment(0.0, 1.5, 2e-3)
    path = write_ssp(system, tmp_path / "oscillator.ssp", description="a mass on a spring-damper")
    back = read_ssp(path, extract_dir=tmp_path / "unpacked")
    assert _described(back) == _described(system)
    assert [str(c) for c in back.connections] == [str(c) for c in system.connections]
    assert type(back.components["spring"].parameters["k"]) is int
    with zipfile.ZipFile(path) as archive:                 # each component's values bound on the component
        assert {f"resources/{n}.ssv" for n in system.components} <= set(archive.namelist())
    assert read_ssv(tmp_path / "unpacked" / "resources" / "mass.ssv") == system.components["mass"].parameters
    back.validate()
    ours = simulate(system, JacobiConfig(2e-3), Experiment(stop_time=0.1, observe=("mass.x",)))
    theirs = simulate(back, JacobiConfig(2e-3), Experiment(stop_time=0.1, observe=("mass.x",)))
    assert list(theirs["mass.x"]) == list(ours["mass.x"])
    # two instances of one FMU share one archive entry and keep their own parameters
    two = read_ssp(write_ssp(two_body(fmus), tmp_path / "two_body.ssp"), extract_dir=tmp_path / "two")
    with zipfile.ZipFile(tmp_path / "two_body.ssp") as archive:
        assert sum(n.endswith(".fmu") for n in archive.namelist()) == 2
    assert two.components["mass1"].fmu == two.components["mass2"].fmu
    assert two.components["mass2"].parameters == two_body(fmus).components["mass2"].parameters
    # two different FMU files of one name cannot share resources/<name>.fmu: refused with the reason
    other = tmp_path / "elsewhere" / fmus["PointMass"].name
    other.parent.mkdir()
    other.write_bytes(fmus["SpringDamper"].read_bytes())
    clash = two_body(fmus)
    clash.add_component("mass3", other)
    with pytest.raises(SystemDefinitionError, match="two different FMU files are named"):
        write_ssp(clash, tmp_path / "clash.ssp")


def test_write_osp_then_read_osp_gives_the_same_system(fmus, tmp_path):
    system = two_body(fmus)
    system.experiment = DefaultExperiment(0.0, 1.0, 1e-3)
    groups = {"mass1": [port("LinearMechanicalPort", "a", ("F",), ("v",))],
              "spring": [port("LinearMechanicalPort", "a", ("F_a",), ("v_a",))]}
    for model, ports in (("PointMass", groups["mass1"]), ("SpringDamper", groups["spring"])):
        (tmp_path / f"{model}_OspModelDescription.xml").write_bytes(write_osp_model_description(ports))
    assert read_osp_model_description(tmp_path / "PointMass_OspModelDescription.xml") == groups["mass1"]
    path = write_osp(system, tmp_path / "OspSystemStructure.xml", groups, [GroupConnection("spring", "a", "mass1", "a")],
                     comment="bond a as a port connection, bond b as two plain connections")
    text = path.read_text()
    assert text.count("<VariableGroupConnection>") == 1 and text.count("<VariableConnection>") == 2
    back = read_osp(path)
    components, connections, bonds, experiment = _described(back)
    assert (components, connections, experiment) == _described(system)[:2] + (system.experiment,)
    # the port connection is a bond again; the plain pair of bond b is two connections, as the file says
    assert bonds == {"a": ("spring.F_a -> mass1.F", "mass1.v -> spring.v_a")}
    back.validate()
