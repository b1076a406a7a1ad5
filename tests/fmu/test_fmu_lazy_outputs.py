"""Lazy outputs of the softroll slaves (``add_outputs(refresh=)``), on the slave objects themselves: the
SoftLayer's 3 n_top surface arrays, copied from the layer only when read, and the Controller's direct
feedthrough. Each is right after a step, a restored state (in memory and serialised) and an input set,
computed once however often it is read in between, and refused when not finite; the other outputs are
still checked at every step."""
from __future__ import annotations

import math

import numpy as np
import pytest

from softroll.controller import TrajectoryController
from softroll.fmu_src.controller_slave import Controller
from softroll.fmu_src.state_format import FmuState
from softroll.fmu_src.state_machine import STEP_FAILED, Refused
from softroll.fmu_src.softlayer_slave import SoftLayer
from softroll.softlayer.dynamics import LayerStepper

DT = 1e-4                                           # [s]
PRESS = {"contact.x": 0.1, "contact.y": 0.0548, "contact.v_x": 0.05, "contact.omega": -1.0}   # the disc rolling right


def _slave(cls, unzipped, model: str, name: str):
    slave = cls(instance_name=name, resources=str(unzipped[model] / "resources"))
    slave.vr = {v.name: vr for vr, v in slave.vars.items()}
    return slave


def _start(slave, inputs: dict | None = None) -> None:
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    if inputs:
        set_inputs(slave, inputs)


def set_inputs(slave, values: dict) -> None:
    slave.set_real([slave.vr[n] for n in values], list(values.values()))


def get(slave, *names: str) -> list[float]:
    return slave.get_real([slave.vr[n] for n in names])


def step(slave, n: int = 1) -> None:
    for _ in range(n):
        assert slave.do_step(slave.time, DT) is True


def surface_names(layer) -> list[str]:
    n_top = len(layer.uy)
    return [f"surface.{q}[{i}]" for q in ("uy", "Fn", "Ft") for i in range(1, n_top + 1)]


def layer_surface(layer) -> list[float]:
    """The surface arrays as the stepper has them now."""
    s = layer.stepper
    return np.concatenate([s.top_displacement_y, s.top_normal_force, s.top_tangential_force]).tolist()


@pytest.fixture
def layer(unzipped):
    slave = _slave(SoftLayer, unzipped, "SoftLayer", "lazy_layer")
    _start(slave, PRESS)
    return slave


@pytest.fixture
def counted(monkeypatch):
    """Counter of the surface refreshes (reads of LayerStepper.top_displacement_y)."""
    calls = []
    original = LayerStepper.top_displacement_y

    def counting(stepper):
        calls.append(1)
        return original.fget(stepper)
    monkeypatch.setattr(LayerStepper, "top_displacement_y", property(counting))
    return calls


def test_surface_outputs_are_the_layer_s_after_every_step(layer, unzipped):
    names = surface_names(layer)
    lazy = _slave(SoftLayer, unzipped, "SoftLayer", "read_at_the_end")
    _start(lazy, PRESS)
    for _ in range(3):
        step(layer)
        step(lazy)
        assert get(layer, *names) == layer_surface(layer)          # read at every step
    assert get(lazy, *names) == get(layer, *names)                 # read only once, at the end
    assert any(v != 0.0 for v in get(layer, *names))


def test_surface_outputs_read_before_initialization_follow_it(unzipped):
    layer = _slave(SoftLayer, unzipped, "SoftLayer", "early_reader")
    names = surface_names(layer)
    assert get(layer, *names) == [0.0] * len(names)                # no layer yet
    layer.setup_experiment(0.0)
    layer.enter_initialization_mode()
    assert get(layer, *names) == [0.0] * len(names)                # as a master reads in initialisation mode
    layer.exit_initialization_mode()
    assert get(layer, *names) == layer_surface(layer) and any(v != 0.0 for v in get(layer, *names))


def test_surface_read_twice_in_a_step_is_computed_once(layer, counted):
    names = surface_names(layer)
    step(layer)
    assert counted == []                                            # a step copies no surface array
    first = get(layer, *names)
    assert get(layer, *names[::-1]) == first[::-1] and get(layer, names[7], "contact.F_y")[0] == first[7]
    set_inputs(layer, {"contact.v_x": 0.06})                       # an input: the surface does not depend on it
    assert get(layer, names[0]) == first[:1]
    assert len(counted) == 1
    step(layer)
    assert get(layer, *names) != first and len(counted) == 2


@pytest.mark.parametrize("read_before_saving", [True, False])
def test_surface_outputs_follow_a_restored_state(layer, unzipped, read_before_saving):
    names = surface_names(layer)
    step(layer, 2)
    at_save = layer_surface(layer)
    if read_before_saving:
        assert get(layer, *names) == at_save
    state = layer._get_fmu_state()
    k = [len(p.values) for p in layer._outputs].index(len(names))
    assert state.arrays[f"outputs.{k}"].tolist() == at_save        # the state holds them as a read gives them
    blob = layer._fmu_state_to_bytes(state)
    step(layer, 2)
    assert get(layer, *names) != at_save
    layer._set_fmu_state(state)
    assert get(layer, *names) == at_save
    step(layer)
    assert get(layer, *names) != at_save
    edited = FmuState(state.header, {**state.arrays, f"outputs.{k}": np.zeros(len(names))})
    layer._set_fmu_state(edited)                                    # the surface follows the model, not the copy
    assert get(layer, *names) == at_save
    fresh = _slave(SoftLayer, unzipped, "SoftLayer", "restored")   # serialised, into an instance never stepped
    fresh._set_fmu_state(fresh._fmu_state_from_bytes(blob))
    assert get(fresh, *names) == at_save
    step(layer)
    step(fresh)
    assert get(fresh, *names) == get(layer, *names)


def test_a_non_finite_surface_output_is_refused_when_read(layer, monkeypatch):
    names = surface_names(layer)
    step(layer)
    good = get(layer, *names)
    step(layer)
    original = LayerStepper.top_normal_force

    def broken(stepper):
        values = original.fget(stepper)
        values[4] = math.nan
        return values
    monkeypatch.setattr(LayerStepper, "top_normal_force", property(broken))
    with pytest.raises(Refused, match=r"non-finite surface\.Fn\[5\] = nan"):
        get(layer, *names)
    with pytest.raises(Refused, match="non-finite"):                 # stays refused: no stale value served
        get(layer, names[0])
    assert all(math.isfinite(v) for v in get(layer, "contact.F_x", "contact.F_y", "elastic_energy"))
    monkeypatch.setattr(LayerStepper, "top_normal_force", original)
    assert get(layer, *names) == layer_surface(layer) != good


def test_a_non_finite_wrench_still_fails_the_step(layer, monkeypatch):
    step(layer)
    before = get(layer, "contact.F_x", "contact.F_y", "contact.tau", *surface_names(layer))
    original = LayerStepper.step

    def step_to_nan(stepper, *args):
        original(stepper, *args)
        stepper.wrench = np.array([math.nan, 1.0, 0.0])
    monkeypatch.setattr(LayerStepper, "step", step_to_nan)
    assert layer.do_step(layer.time, DT) is False
    assert layer.phase == STEP_FAILED and "non-finite outputs contact.F_x = nan" in layer.log_queue[-1].msg
    assert get(layer, "contact.F_x", "contact.F_y", "contact.tau", *surface_names(layer)) == before   # undone


@pytest.fixture
def controller(unzipped, monkeypatch):
    slave = _slave(Controller, unzipped, "Controller", "lazy_controller")
    calls = []
    original = TrajectoryController.__call__

    def counting(law, *args):
        calls.append(args)
        return original(law, *args)
    monkeypatch.setattr(TrajectoryController, "__call__", counting)
    slave.evaluations = calls
    return slave


def test_an_input_set_recomputes_the_feedthrough_output(controller):
    c, calls = controller, controller.evaluations
    _start(c, {"actuator.x": 0.08, "actuator.v": 0.0})
    force = get(c, "actuator.F")
    assert get(c, "actuator.F", "x_d", "error")[0] == force[0] and len(calls) == 1      # computed once
    set_inputs(c, {"actuator.x": 0.07})
    moved = get(c, "actuator.F", "error")
    assert len(calls) == 2 and calls[-1] == (0.0, 0.07, 0.0)
    law = c.law(0.0, 0.07, 0.0)
    assert moved == [law.force, law.error] and moved[0] != force[0]
    assert c.do_step(0.0, 0.5) is True                              # the time moves the set point
    assert get(c, "x_d") == [c.law(0.5, 0.07, 0.0).x_d] and calls[-2] == (0.5, 0.07, 0.0)


def test_a_new_start_time_recomputes_the_feedthrough_output(controller):
    c = controller
    before = get(c, "x_d")                                          # before initialisation: at t = 0 s
    c.setup_experiment(0.5)                                         # mid-move (trajectory.t_start = 0 s)
    assert get(c, "x_d") == [c.law(0.5, *c.measured).x_d] != before
    c.enter_initialization_mode()
    c.exit_initialization_mode()
    assert get(c, "x_d") == [c.law(0.5, *c.measured).x_d]


def test_feedthrough_outputs_follow_a_restored_state(controller):
    c = controller
    _start(c, {"actuator.x": 0.08, "actuator.v": 0.01})
    c.do_step(0.0, 0.4)
    at_save = get(c, "actuator.F", "x_d", "v_d", "error")
    state = c._get_fmu_state()
    set_inputs(c, {"actuator.x": 0.02})
    c.do_step(0.4, 0.4)
    assert get(c, "actuator.F", "x_d", "v_d", "error") != at_save
    c._set_fmu_state(state)
    assert get(c, "actuator.F", "x_d", "v_d", "error") == at_save
