"""FMI 2.0 call discipline of every softroll FMU, through the FMI interface in child processes: calls in the
wrong state, communication points that are not the FMU's time, steps that are not positive and finite or
too long, non-finite and absurd inputs, calls after terminate, fixed parameters after initialisation. Each
refusal is fmi2Error (a failed step fmi2Discard) with its reason logged, and changes nothing; no output is
ever non-finite with fmi2OK; the instance goes on where FMI 2.0 says it may."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest
from fmpy import extract

pytestmark = pytest.mark.slow       # each case drives an FMU in a child process

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fmu"))
from fmu_helpers import DISCARD, ERROR, OK, run_child  # noqa: E402

MODELS = ("Disc", "Controller", "SoftLayer")
#: per model: step [s], a fixed parameter with a valid and an invalid value, an output, an input
CONFIG = {
    "Disc": {"dt": 0.01, "parameter": "mass", "valid": 3.0, "invalid": -1.0, "output": "contact.x",
             "input": "actuator.F"},
    "Controller": {"dt": 0.01, "parameter": "kp", "valid": 1000.0, "invalid": -1.0, "output": "actuator.F",
                   "input": "actuator.x"},
    "SoftLayer": {"dt": 1e-4, "parameter": "disc_radius", "valid": 0.05, "invalid": -1.0,
                  "output": "contact.F_y", "input": "contact.x"},
}

CHILD_SEQUENCE = r"""
import time
folder, cfg = Path(sys.argv[1]), json.loads(sys.argv[2])
dt, nan, inf = cfg["dt"], math.nan, math.inf
finite = lambda values: all(math.isfinite(v) for v in values)
out = {}
s, ref = Slave(folder, "s"), Slave(folder, "ref")
f = s.fmu
out["step_before_init"] = s.record(f.doStep, 0.0, dt)
out["enter_before_setup"] = s.record(f.enterInitializationMode)
out["exit_before_enter"] = s.record(f.exitInitializationMode)
out["terminate_before_init"] = s.record(f.terminate)
s.initialize()
ref.initialize()
out["steps_after_late_init"] = [s.step(dt) for _ in range(2)] + [ref.step(dt) for _ in range(2)]
out["matches_fresh"] = s.outputs() == ref.outputs()
out["setup_after_init"] = s.record(f.setupExperiment, None, 0.0)
out["enter_after_init"] = s.record(f.enterInitializationMode)
out["exit_after_init"] = s.record(f.exitInitializationMode)
t, before = s.time, s.outputs()
bad = {"ahead": (t + dt, dt), "behind": (t - dt, dt), "restart": (0.0, dt), "negative": (t, -dt),
       "zero": (t, 0.0), "nan_step": (t, nan), "inf_step": (t, inf), "nan_time": (nan, dt), "inf_time": (inf, dt)}
out["bad_steps"] = {name: s.record(f.doStep, a, b) for name, (a, b) in bad.items()}
out["unchanged"] = s.outputs() == before
out["step_on"] = [s.step(dt), ref.step(dt)]
out["still_matches_fresh"] = s.outputs() == ref.outputs()
out["within_tolerance"] = s.record(f.doStep, s.time + 1e-13, dt)
s.time += 1e-13 + dt
start = time.perf_counter()
out["huge"] = s.record(f.doStep, s.time, 1e300)
out["huge_seconds"] = time.perf_counter() - start
out["huge_outputs_finite"] = finite(s.outputs())
s.time += 1e300 if out["huge"][0] == OK else 0.0
out["after_huge"] = s.record(f.doStep, s.time, dt)
out["terminate"] = s.record(f.terminate)
out["after_terminate"] = {"step": s.record(f.doStep, s.time, dt),
                          "set_input": s.record(f.setReal, [s.vars[cfg["input"]].valueReference], [0.1]),
                          "terminate": s.record(f.terminate),
                          "get": s.record(f.getReal, [s.vars[cfg["output"]].valueReference])}
out["reset"] = s.record(f.reset)
s.initialize()
out["step_after_reset"] = s.step(dt)

p = Slave(folder, "p")                      # fixed parameters and outputs
vr = p.vars[cfg["parameter"]].valueReference
out["parameter_before_init"] = p.record(p.fmu.setReal, [vr], [cfg["valid"]])
p.fmu.setupExperiment(startTime=0.0)
p.fmu.enterInitializationMode()
out["parameter_in_init_mode"] = p.record(p.fmu.setReal, [vr], [cfg["valid"]])
p.fmu.exitInitializationMode()
out["parameter_after_init"] = p.record(p.fmu.setReal, [vr], [cfg["invalid"]])
out["parameter_kept"] = p.get(cfg["parameter"]) == [cfg["valid"]]
out["set_output"] = p.record(p.fmu.setReal, [p.vars[cfg["output"]].valueReference], [1.0])
out["set_mixed"] = p.record(p.fmu.setReal, [p.vars[cfg["input"]].valueReference, vr], [0.123, cfg["valid"]])
out["mixed_input_kept"] = p.get(cfg["input"]) != [0.123]

q = Slave(folder, "q")                      # the stop time
q.fmu.setupExperiment(startTime=0.0, stopTime=2 * dt)
q.fmu.enterInitializationMode()
q.fmu.exitInitializationMode()
out["to_stop"] = [q.step(dt), q.step(dt)]
out["past_stop"] = q.record(q.fmu.doStep, q.time, dt)

e = Slave(folder, "e")                      # a failed initialisation
out["invalid_init"] = e.record(lambda: e.initialize(**{cfg["parameter"]: cfg["invalid"]}))
out["after_invalid_init"] = {"step": e.record(e.fmu.doStep, 0.0, dt), "terminate": e.record(e.fmu.terminate)}
out["reset_after_error"] = e.record(e.fmu.reset)
e.initialize()
out["step_after_error_reset"] = e.step(dt)
emit(out)
"""

CHILD_INPUTS = r"""
folder, dt = Path(sys.argv[1]), float(sys.argv[2])
s = Slave(folder, "s")
s.initialize()
inputs = [v.name for v in s.md.modelVariables if v.causality == "input"]
reals = [v.name for v in s.md.modelVariables if v.causality == "output" and v.type == "Real"]

def read():
    seen = len(s.logs)
    try:
        return [OK, s.get(*reals)]
    except Exception:
        return [ERROR, "\n".join(m for _, m in s.logs[seen:])]

saved = s.fmu.getFMUstate()
out = {"non_finite": [], "absurd": []}
for name in inputs:
    start = s.get(name)
    for value in (math.nan, math.inf, -math.inf):
        status, log = s.record(s.fmu.setReal, [s.vars[name].valueReference], [value])
        out["non_finite"].append([name, repr(value), status, log, s.get(name) == start])
for name in inputs:
    for value in (1e300, -1e300, 1e308, -1e308):
        s.fmu.setFMUstate(saved)
        s.time = 0.0
        set_status = s.record(s.fmu.setReal, [s.vars[name].valueReference], [value])[0]
        before = read()
        step, log = s.record(s.fmu.doStep, 0.0, dt)
        after = read()
        out["absurd"].append({"input": name, "value": value, "set": set_status, "before": before, "step": step,
                              "log": log, "after": after})
emit(out)
"""


@pytest.fixture(scope="module")
def folders(fmu_dir, tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("hostile_discipline")
    return {m: extract(str(fmu_dir / f"{m}.fmu"), str(root / m)) for m in MODELS}


@pytest.fixture(scope="module")
def sequence(folders, tmp_path_factory) -> dict[str, dict]:
    """The call sequence's findings per model (one child each)."""
    return {m: run_child(CHILD_SEQUENCE, folders[m], json.dumps(CONFIG[m]), cwd=tmp_path_factory.mktemp(m))
            for m in MODELS}


@pytest.fixture(scope="module")
def inputs(folders, tmp_path_factory) -> dict[str, dict]:
    """The hostile inputs' findings per model (one child each)."""
    return {m: run_child(CHILD_INPUTS, folders[m], CONFIG[m]["dt"], cwd=tmp_path_factory.mktemp(m)) for m in MODELS}


def refused(record, *words: str) -> bool:
    """``record`` ([status, log]) is fmi2Error with a log containing every word."""
    status, log = record
    return status == ERROR and all(w in log for w in words)


@pytest.mark.parametrize("model", MODELS)
def test_calls_before_initialization_are_refused_and_a_later_initialization_works(sequence, model):
    r = sequence[model]
    assert refused(r["step_before_init"], "fmi2DoStep is not allowed in state 'instantiated'", "initialize")
    assert refused(r["enter_before_setup"], "call fmi2SetupExperiment first")
    assert refused(r["exit_before_enter"], "fmi2ExitInitializationMode is not allowed in state 'instantiated'")
    assert refused(r["terminate_before_init"], "fmi2Terminate is not allowed in state 'instantiated'")
    assert r["steps_after_late_init"] == [OK] * 4 and r["matches_fresh"]   # as a fresh instance: not broken
    for call in ("setup", "enter", "exit"):
        assert refused(r[f"{call}_after_init"], "is not allowed in state 'step complete'"), call


@pytest.mark.parametrize("model", MODELS)
def test_steps_at_another_time_or_not_positive_and_finite_are_refused_and_change_nothing(sequence, model):
    r = sequence[model]
    bad = r["bad_steps"]
    for case in ("ahead", "behind", "restart", "nan_time", "inf_time"):
        assert refused(bad[case], "fmi2DoStep refused: the communication point"), (case, bad[case])
    assert refused(bad["behind"], "(backwards)") and refused(bad["restart"], "(backwards)")
    for case in ("negative", "zero", "nan_step", "inf_step"):
        assert refused(bad[case], "the step size must be finite and > 0 s"), (case, bad[case])
    assert r["unchanged"] and r["step_on"] == [OK, OK] and r["still_matches_fresh"]
    assert r["within_tolerance"][0] == OK                       # 1e-13 s off: the same communication point


@pytest.mark.parametrize("model", MODELS)
def test_a_step_of_1e300_s_returns_at_once_and_never_with_a_non_finite_output(sequence, model):
    r = sequence[model]
    assert r["huge_seconds"] < 1.0 and r["huge_outputs_finite"]
    if model == "SoftLayer":            # too many internal steps: refused before it runs; the instance goes on
        assert refused(r["huge"], "fmi2DoStep refused", "internal steps", "max_substep")
        assert r["after_huge"][0] == OK
    elif model == "Disc":               # the motion overflows: the step fails, undone; no further step
        assert r["huge"][0] == DISCARD and "do_step failed" in r["huge"][1]
        assert refused(r["after_huge"], "not allowed in state 'step failed'", "do_step failed")
    else:                               # no state: the law at t = 1e300 s, finite
        assert r["huge"][0] == OK and r["after_huge"][0] == OK


@pytest.mark.parametrize("model", MODELS)
def test_after_terminate_only_reads_and_reset_are_allowed(sequence, model):
    r = sequence[model]
    assert r["terminate"][0] == OK
    after = r["after_terminate"]
    assert refused(after["step"], "not allowed in state 'terminated'")
    assert refused(after["set_input"], "not allowed in state 'terminated'")
    assert refused(after["terminate"], "not allowed in state 'terminated'")
    assert after["get"][0] == OK
    assert r["reset"][0] == OK and r["step_after_reset"] == OK


@pytest.mark.parametrize("model", MODELS)
def test_fixed_parameters_after_initialization_and_outputs_cannot_be_set(sequence, model):
    r, name = sequence[model], CONFIG[model]["parameter"]
    assert r["parameter_before_init"][0] == OK and r["parameter_in_init_mode"][0] == OK
    assert refused(r["parameter_after_init"], f"{name} is a fixed parameter", "state 'step complete'")
    assert r["parameter_kept"]
    assert refused(r["set_output"], f"{CONFIG[model]['output']} is an output")
    assert refused(r["set_mixed"], "fixed parameter") and r["mixed_input_kept"]   # all or nothing


@pytest.mark.parametrize("model", MODELS)
def test_the_stop_time_is_not_passed(sequence, model):
    r = sequence[model]
    assert r["to_stop"] == [OK, OK] and refused(r["past_stop"], "passes the stop time")


@pytest.mark.parametrize("model", MODELS)
def test_a_failed_initialization_is_an_error_and_reset_recovers(sequence, model):
    r = sequence[model]
    assert refused(r["invalid_init"], "invalid parameter", CONFIG[model]["parameter"])
    assert refused(r["after_invalid_init"]["step"], "not allowed in state 'error'", "invalid parameter")
    assert refused(r["after_invalid_init"]["terminate"], "not allowed in state 'error'")
    assert r["reset_after_error"][0] == OK and r["step_after_error_reset"] == OK


@pytest.mark.parametrize("model", MODELS)
def test_non_finite_inputs_are_refused_and_kept_out(inputs, model):
    for name, value, status, log, kept in inputs[model]["non_finite"]:
        assert status == ERROR and f"input {name} must be finite, got {value}" in log and kept, (name, value, log)


@pytest.mark.parametrize("model", MODELS)
def test_absurd_inputs_never_give_a_non_finite_output_with_ok(inputs, model):
    for case in inputs[model]["absurd"]:
        assert case["set"] == OK, case                           # finite: accepted
        for reading in (case["before"], case["after"]):
            status, values = reading
            assert status == ERROR or all(math.isfinite(v) for v in values), case
            if status == ERROR:
                assert "non-finite" in values, case               # the read fails naming the output
        assert case["step"] in (OK, DISCARD), case
        if case["step"] == DISCARD:                               # undone: the outputs of the step's start
            assert "do_step failed" in case["log"] and case["after"] == case["before"], case
