"""The native loader's per-call path (fmu_src/native/softroll_fmi2.c): a slave's log reaches the FMI logger
whenever a call queues it, however many silent calls came before and after (the loader drains the log
queue only when it holds records); value references and numbers reach the setters as lists of Python ints
and floats, ints or bools; what a getter returns converts as the helper's struct code converts it, the exact
types the slaves return in C, anything else (tuples, numpy scalars, generators, wrong lengths or types)
through that code, with its errors."""
from __future__ import annotations

import math

from fmu_helpers import DISCARD, ERROR, OK, WARNING, run_child

DT = 1e-3                                           # [s]
DISC_EFFORTS = {"contact.F_x": 0.0, "contact.F_y": 0.0, "contact.tau": 0.0, "actuator.F": 0.0}


def _silent_rounds(slave, inputs: dict, n: int) -> None:
    for _ in range(n):
        slave.set_many(inputs)
        assert slave.step(DT) == OK
        slave.outputs()


def test_a_warning_after_silent_calls_reaches_the_logger_once(open_slave):
    layer = open_slave("SoftLayer")
    layer.initialize(**{"initial.equilibrium": False})
    above = {"contact.x": 0.2, "contact.y": 0.005 + 0.05 + 1e-3, "contact.v_x": 1.0}   # 1 mm above the layer
    seen = len(layer.logs)
    _silent_rounds(layer, above, 8)
    assert layer.logs[seen:] == []
    layer.set_many({"contact.x": 0.25})             # the step ends at x = 0.251 m, past the layer's end
    assert layer.step(DT) == OK
    (status, message), = layer.logs[seen:]
    assert status == WARNING and "LayerEdgeWarning" in message and "past its end" in message
    _silent_rounds(layer, {**above, "contact.x": 0.26}, 4)          # stated once: nothing more
    assert len(layer.logs) == seen + 1


def test_an_error_after_silent_calls_reaches_the_logger_once(open_slave):
    disc = open_slave("Disc")
    disc.initialize(**{"y0": 1.0, **DISC_EFFORTS})
    seen = len(disc.logs)
    _silent_rounds(disc, DISC_EFFORTS, 30)
    assert disc.logs[seen:] == []
    disc.set_many({"contact.F_x": 1e308, "actuator.F": 1e308})       # the step fails: the slave logs why
    assert disc.step(DT) == DISCARD
    (error, cause), (discard, returned) = disc.logs[seen:]
    assert error == ERROR and "do_step failed" in cause and discard == DISCARD and "returned False" in returned
    for _ in range(10):                                              # reads are allowed in step failed
        disc.outputs()
    assert len(disc.logs) == seen + 2
    assert disc.step(DT) == ERROR and "not allowed in state 'step failed'" in disc.logs[-1][1]
    assert len(disc.logs) == seen + 3


CONVERSIONS = r"""
import numpy as np
folder = Path(sys.argv[1])
s = Slave(folder, "probe")
cls = sys.modules["controller_slave"].Controller   # patched before the first call of each method
returns, received = [], []
cls.get_real = cls.get_integer = cls.get_boolean = cls.get_string = lambda self, vrs: returns.pop(0)
cls.set_real = lambda self, vrs, values: received.append(["real", vrs, values])
cls.set_integer = lambda self, vrs, values: received.append(["integer", vrs, values])
cls.set_boolean = lambda self, vrs, values: received.append(["boolean", vrs, values])
cls.set_string = lambda self, vrs, values: received.append(["string", vrs, values])

def get(function, n, value):
    returns.append(value)
    seen = len(s.logs)
    try:
        out = [v.decode() if isinstance(v, bytes) else v for v in function(list(range(n)))]
        out = [repr(v) if isinstance(v, float) and not math.isfinite(v) else v for v in out]
    except Exception:
        out = None
    return [out, [m for _, m in s.logs[seen:]]]

def typed(v):
    return [type(v).__name__, repr(v)]

result = {
    "real": [get(s.fmu.getReal, 4, v) for v in (
        [1.5, -0.0, math.inf, math.nan], (1.0, 2.0, 3.0, 4.0), [np.float64(0.5), 1, True, 2.5],
        (x for x in [1.0, 2.0, 3.0, 4.0]), [1.0, 2.0, 3.0], [1.0, 2.0, 3.0, "x"], [1.0, 2.0, 3.0, 2**1100],
        [], 7)],
    "integer": [get(s.fmu.getInteger, 2, v) for v in (
        [3, -7], [True, np.int64(5)], [2**31, 0], [-2**31, 2**31 - 1], [1.0, 2], [2**70, 0])],
    "boolean": [get(s.fmu.getBoolean, 4, v) for v in (
        [True, False, True, False], [1, 0, "x", None], [5, -1, 0, 2**70], np.array([0.0, 2.0, 0.0, 1.0]))],
    "string": [get(s.fmu.getString, 3, v) for v in (["a", "b\0c", 5], ("", "d", "\u00fc"), ["a"])],
    "empty": get(s.fmu.getReal, 0, []),
}
s.fmu.setReal([0, 1], [0.5, -0.0])
s.fmu.setInteger([3], [-2**31])
s.fmu.setBoolean([0, 1, 2], [0, 1, 7])
s.fmu.setReal([], [])
s.fmu.setString([4, 5], ["x", "\u00fc"])
result["set"] = [[kind, [typed(v) for v in vrs], [typed(v) for v in values], type(vrs).__name__,
                  type(values).__name__] for kind, vrs, values in received]
emit(result)
"""


def test_values_convert_as_the_helpers_struct_code_does(unzipped, tmp_path):
    result = run_child(CONVERSIONS, unzipped["Controller"], cwd=tmp_path)
    ok = lambda values: [values, []]                                # noqa: E731 - the expected shape
    fails = lambda message: [None, [message]]                       # noqa: E731
    real = result["real"]
    assert real[:4] == [ok([1.5, -0.0, "inf", "nan"]), ok([1.0, 2.0, 3.0, 4.0]), ok([0.5, 1.0, 1.0, 2.5]),
                        ok([1.0, 2.0, 3.0, 4.0])]
    assert math.copysign(1.0, real[0][0][1]) == -1.0                # -0.0 kept
    for got, message in zip(real[4:], ("fmi2GetReal: ValueError: get_real returned 3 values for 4 value references",
                                       "fmi2GetReal: struct.error: required argument is not a float",
                                       "fmi2GetReal: struct.error: required argument is not a float",
                                       "fmi2GetReal: ValueError: get_real returned 0 values for 4 value references",
                                       "fmi2GetReal: TypeError: 'int' object is not iterable")):
        assert got[0] is None and len(got[1]) == 1 and got[1][0].startswith(message), (got, message)
    integer = result["integer"]
    assert integer[:2] == [ok([3, -7]), ok([1, 5])] and integer[3] == ok([-2**31, 2**31 - 1])
    for got, message in ((integer[2], "'i' format requires -2147483648 <= number <= 2147483647"),
                         (integer[4], "required argument is not an integer"),
                         (integer[5], "argument out of range")):
        assert got[0] is None and len(got[1]) == 1 and f"fmi2GetInteger: struct.error: {message}" in got[1][0], got
    assert result["boolean"] == [ok([1, 0, 1, 0]), ok([1, 0, 1, 0]), ok([1, 1, 0, 1]), ok([0, 1, 0, 1])]
    assert result["string"][:2] == [ok(["a", "b c", "5"]), ok(["", "d", "\u00fc"])]
    assert result["string"][2][0] is None and result["string"][2][1][0].startswith(
        "fmi2GetString: ValueError: get_string returned 1 values for 3 value references")
    assert result["empty"] == ok([])
    assert result["set"] == [
        ["real", [["int", "0"], ["int", "1"]], [["float", "0.5"], ["float", "-0.0"]], "list", "list"],
        ["integer", [["int", "3"]], [["int", str(-2**31)]], "list", "list"],
        ["boolean", [["int", "0"], ["int", "1"], ["int", "2"]], [["bool", "False"], ["bool", "True"], ["bool", "True"]],
         "list", "list"],
        ["real", [], [], "list", "list"],
        ["string", [["int", "4"], ["int", "5"]], [["str", "'x'"], ["str", "'\u00fc'"]], "list", "list"]]
