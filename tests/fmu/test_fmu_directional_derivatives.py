"""fmi2GetDirectionalDerivative, served by the native loader (``SoftrollSlave.get_directional_derivative``).

FMI 2.0 co-simulation: the partial derivatives of the outputs with respect to the inputs at the current
communication point, the state held. Checked, through fmpy's ``FMU2Slave.getDirectionalDerivative``, against
central differences of the FMUs themselves (set an input, read the outputs, no step) and against the model
structure: nonzero only for the direct-feedthrough pairs that ``ModelStructure`` lists.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from fmu_helpers import ERROR

MODELS = ("SoftLayer", "Disc", "Controller")


def _structure(slave) -> dict[str, set[str]]:
    """Output name -> the input names ModelStructure lists among its dependencies."""
    root = ET.parse(slave.md_path).getroot()
    variables = list(root.iter("ScalarVariable"))
    out = {}
    for unknown in root.find("ModelStructure").find("Outputs"):
        name = variables[int(unknown.get("index")) - 1].get("name")
        deps = [variables[int(i) - 1] for i in unknown.get("dependencies", "").split()]
        out[name] = {v.get("name") for v in deps if v.get("causality") == "input"}
    return out


def _ports(slave) -> tuple[list, list]:
    variables = slave.md.modelVariables
    inputs = [v for v in variables if v.causality == "input" and v.type == "Real"]
    outputs = [v for v in variables if v.causality == "output" and v.type == "Real"][:12]
    return inputs, outputs


def _central_difference(slave, name: str, outputs, value: float, eps: float) -> np.ndarray:
    """d outputs / d input ``name`` from the FMU's own outputs at value +- eps, no step between."""
    rows = []
    for x in (value + eps, value - eps):
        slave.set_many({name: x})
        rows.append(slave.get(*[o.name for o in outputs]))
    slave.set_many({name: value})
    return (np.array(rows[0]) - np.array(rows[1])) / (2 * eps)


@pytest.mark.parametrize("model", MODELS)
def test_the_fmus_provide_directional_derivatives_that_match_their_own_differences(model, open_slave, unzipped):
    slave = open_slave(model)
    slave.md_path = unzipped[model] / "modelDescription.xml"
    assert slave.md.coSimulation.providesDirectionalDerivative
    parameters = {"kp": 3217.0, "kd": 211.0} if model == "Controller" else {}
    slave.initialize(**parameters)
    assert slave.step(0.01) == 0
    inputs, outputs = _ports(slave)
    structure = _structure(slave)
    for known in inputs:
        value = slave.get(known.name)[0]
        seed = 0.7
        derivative = np.array(slave.fmu.getDirectionalDerivative([o.valueReference for o in outputs],
                                                                 [known.valueReference], [seed])) / seed
        eps = 1e-6 * max(1.0, abs(value))
        difference = _central_difference(slave, known.name, outputs, value, eps)
        for out, d, fd in zip(outputs, derivative, difference):
            feedthrough = known.name in structure[out.name]
            if not feedthrough:
                assert d == 0.0 and fd == 0.0, (out.name, known.name, d, fd)
            else:
                assert d != 0.0 and math.isclose(d, fd, rel_tol=1e-5), (out.name, known.name, d, fd)
    if model == "Controller":       # the PD law's own derivatives, with the gains set above
        F = next(o for o in outputs if o.name == "actuator.F")
        refs = [slave.vars["actuator.x"].valueReference, slave.vars["actuator.v"].valueReference]
        assert slave.fmu.getDirectionalDerivative([F.valueReference], refs, [1.0, 0.0]) == [-3217.0]
        assert slave.fmu.getDirectionalDerivative([F.valueReference], refs, [2.0, -1.0]) == [-2 * 3217.0 + 211.0]
    else:                           # the layer's wrench and the disc's motion depend on the inputs via the step
        assert all(not deps for deps in structure.values())


def test_the_derivative_of_a_sum_of_seeds_is_the_sum_of_the_derivatives(open_slave):
    slave = open_slave("Controller")
    slave.initialize()
    slave.step(0.2)
    refs = [slave.vars[n].valueReference for n in ("actuator.x", "actuator.v")]
    unknowns = [slave.vars[n].valueReference for n in ("actuator.F", "error", "x_d")]
    both = slave.fmu.getDirectionalDerivative(unknowns, refs, [0.3, -2.0])
    apart = np.add(slave.fmu.getDirectionalDerivative(unknowns, refs[:1], [0.3]),
                   slave.fmu.getDirectionalDerivative(unknowns, refs[1:], [-2.0]))
    np.testing.assert_allclose(both, apart, rtol=1e-15)


@pytest.mark.parametrize("call, message", [
    ("unknown_is_input", "value reference {x} is the input actuator.x; the unknowns must be Real outputs"),
    ("known_is_output", "value reference {F} is the output actuator.F; the knowns must be Real inputs"),
    ("known_is_parameter", "value reference {kp} is the parameter kp; the knowns must be Real inputs"),
    ("non_finite_seed", "non-finite seed for actuator.x = nan"),
    ("before_initialisation", "fmi2GetDirectionalDerivative is not allowed in state 'instantiated'"),
])
def test_bad_directional_derivative_calls_are_refused_with_the_reason(call, message, open_slave):
    slave = open_slave("Controller")
    vr = {n: slave.vars[n].valueReference for n in ("actuator.x", "actuator.F", "kp")}
    if call != "before_initialisation":
        slave.initialize()
    args = {"unknown_is_input": ([vr["actuator.x"]], [vr["actuator.x"]], [1.0]),
            "known_is_output": ([vr["actuator.F"]], [vr["actuator.F"]], [1.0]),
            "known_is_parameter": ([vr["actuator.F"]], [vr["kp"]], [1.0]),
            "non_finite_seed": ([vr["actuator.F"]], [vr["actuator.x"]], [math.nan]),
            "before_initialisation": ([vr["actuator.F"]], [vr["actuator.x"]], [1.0])}[call]
    status, log = slave.record(slave.fmu.getDirectionalDerivative, *args)
    assert status == ERROR
    assert message.format(x=vr["actuator.x"], F=vr["actuator.F"], kp=vr["kp"]) in log, log
    if call != "before_initialisation":     # a refusal changes nothing: the next call is served
        assert slave.fmu.getDirectionalDerivative([vr["actuator.F"]], [vr["actuator.x"]], [1.0]) == [-5000.0]
