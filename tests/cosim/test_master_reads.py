"""The choke point's reads: outputs are read once until a call that could change them (a set, a step, a
restored state, a reset, an initialisation call), the master's recorded variables come with the coupled
outputs in one call, and Integers and Booleans are read through value buffers as Reals are; a model
description is parsed once per process until its FMU file changes."""
from __future__ import annotations

import ctypes
import logging
import math
import shutil

import numpy as np
import pytest
from fmpy.fmi2 import fmi2Real, fmi2ValueReference

from softroll.cosim import FmuCallError, FmuInstance, System, SystemDefinitionError
from softroll.cosim.fmu import ValueRefs


def gets(caplog) -> list[str]:
    """The fmi2GetReal calls of ``FmuInstance.get`` logged so far (one record per call that reached the FMU)."""
    return [r.getMessage() for r in caplog.records if ".fmi2GetReal((" in r.getMessage()]


@pytest.fixture
def mass(fmus, caplog):
    caplog.set_level(logging.DEBUG, logger="cosim.fmu")       # before the instance: it decides on logging then
    with FmuInstance(fmus["PointMass"], "mass") as fmu:
        fmu.set_values({"v0": 2.0})
        fmu.setup_experiment(0.0)
        fmu.enter_initialization_mode()
        fmu.exit_initialization_mode()
        yield fmu


def test_outputs_are_read_again_only_after_a_call_that_could_change_them(mass, caplog):
    refs, force = mass.real_refs(["x", "v"]), mass.real_refs(["F"])
    assert list(mass.get(refs)) == [0.0, 2.0]
    assert list(mass.get(refs)) == [0.0, 2.0] and len(gets(caplog)) == 1      # nothing changed: not read
    mass.do_step(0.0, 0.5)
    assert list(mass.get(refs)) == [1.0, 2.0] and len(gets(caplog)) == 2
    state = mass.get_state()
    mass.get(refs)
    assert len(gets(caplog)) == 2                                             # saving a state changes nothing
    mass.set_real(force, [4.0])
    mass.do_step(0.5, 0.5)
    assert list(mass.get(refs)) == [2.5, 4.0] and len(gets(caplog)) == 3
    mass.set_state(state, 0.5)
    assert list(mass.get(refs)) == [1.0, 2.0] and len(gets(caplog)) == 4
    mass.free_state(state)


def test_an_input_set_rereads_a_feedthrough_output(fmus):
    with FmuInstance(fmus["SpringDamper"], "spring") as spring:
        spring.set_values({"k": 100.0, "d": 10.0, "s0": 0.1})
        spring.setup_experiment(0.0)
        spring.enter_initialization_mode()
        spring.exit_initialization_mode()
        force, ends = spring.real_refs(["F_a"]), spring.real_refs(["v_a", "v_b"])
        assert list(spring.get(force)) == [-10.0]
        spring.set_real(ends, [0.5, 0.0])                     # F_a = -(k s + d (v_a - v_b)), directly
        assert list(spring.get(force)) == [-15.0]


def test_read_along_refs_come_with_the_next_read(mass, caplog):
    coupled, recorded = mass.real_refs(["x"]), mass.real_refs(["v", "kinetic_energy", "x"])
    mass.read_along(recorded)
    mass.do_step(0.0, 0.5)
    assert list(mass.get(coupled)) == [1.0]
    assert gets(caplog)[-1].count("'x'") == 2 and "'kinetic_energy'" in gets(caplog)[-1]   # one call for both
    assert list(mass.get(recorded)) == [2.0, 2.0, 1.0] and len(gets(caplog)) == 1
    assert mass.get_values(["v", "kinetic_energy", "x"]) == {"v": 2.0, "kinetic_energy": 2.0, "x": 1.0}
    mass.do_step(0.5, 0.5)
    assert list(mass.get(recorded)) == [2.0, 2.0, 2.0] and len(gets(caplog)) == 2     # read alone when first


def test_a_failing_read_along_leaves_the_read_asked_for_alone(fmu_dir):
    with FmuInstance(fmu_dir / "Controller.fmu", "along_controller") as controller:
        controller.setup_experiment(0.0)
        controller.enter_initialization_mode()
        controller.exit_initialization_mode()
        coupled, x_d = controller.real_refs(["actuator.F"]), controller.real_refs(["x_d"])
        buffer = (fmi2Real * 1)()
        unknown = ValueRefs(("no such variable",), "Real", (fmi2ValueReference * 1)(99999), buffer,
                            np.ctypeslib.as_array(buffer))
        controller.read_along(unknown)
        force = float(controller.get(coupled)[0])         # the combined read failed: read alone
        assert force == controller.get_values(["actuator.F"])["actuator.F"] and math.isfinite(force)
        with pytest.raises(FmuCallError, match="fmi2GetReal.*KeyError: 99999"):
            controller.get(unknown)
        assert list(controller.get(x_d)) == [controller.get_values(["x_d"])["x_d"]]


def test_integers_and_booleans_are_read_through_buffers(fmu_dir):
    with FmuInstance(fmu_dir / "SoftLayer.fmu", "typed_layer") as layer:
        layer.setup_experiment(0.0)
        layer.enter_initialization_mode()
        layer.exit_initialization_mode()
        count, flag = layer.refs(["contact_node_count"], "Integer"), layer.refs(["initial.equilibrium"], "Boolean")
        expected = layer.get_values(["contact_node_count", "initial.equilibrium"])
        assert expected["contact_node_count"] > 0 and expected["initial.equilibrium"]
        assert list(layer.get(count)) == [expected["contact_node_count"]] and list(layer.get(flag)) == [1]
        with pytest.raises(TypeError, match="is Integer, not Real"):
            layer.real_refs(["contact_node_count"])
    assert ctypes.sizeof(count.buffer) == 4                   # fmi2Integer


def test_a_model_description_is_parsed_again_only_when_its_file_changes(fmus, tmp_path):
    path = tmp_path / "Model.fmu"
    shutil.copyfile(fmus["PointMass"], path)
    first = System()
    first.add_component("a", path)
    second = System()
    second.add_component("a", path)
    assert second.model_description("a") is first.model_description("a")       # parsed once
    assert second.variable("a.x").causality == "output"
    shutil.copyfile(fmus["SpringDamper"], path)                                   # the FMU is rebuilt
    third = System()
    third.add_component("a", path)
    assert third.model_description("a").modelName == "SpringDamper"
    with pytest.raises(SystemDefinitionError, match="has no variable 'x'"):
        third.variable("a.x")
