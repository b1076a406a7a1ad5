"""The slaves hold no reference cycle: fmi2FreeInstance and fmi2Reset release a slave (and its model) at once,
not at some later run of Python's cyclic garbage collector (a SoftLayer left for the collector kept about
1.4 MB per instantiate/free cycle; ``benchmarks/bench_leaks.py`` measures the resident memory)."""
from __future__ import annotations

import pytest

from fmu_helpers import OK, run_child

CHILD = r"""
import gc
gc.disable()                                 # only reference counting frees: a cycle would stay
folder, model = Path(sys.argv[1]), sys.argv[2]
live = lambda: sum(type(o).__name__ == model for o in gc.get_objects())
out = {}
s = Slave(folder, "s")
s.initialize()
state = s.fmu.getFMUstate()
out["steps"] = [s.step(1e-4), s.call(s.fmu.doStep, s.time, -1.0)]
s.fmu.setFMUstate(s.fmu.deSerializeFMUstate(s.fmu.serializeFMUstate(state)))
s.fmu.freeFMUstate(state)
s.outputs()
out["live"] = live()
s.fmu.reset()                                # a new slave object replaces the old one
out["after_reset"] = live()
s.fmu.freeInstance()
out["after_free"] = live()
emit(out)
"""


@pytest.mark.parametrize("model", ["Disc", "Controller", "SoftLayer"])
def test_free_and_reset_release_the_slave_at_once(unzipped, tmp_path, model):
    r = run_child(CHILD, unzipped[model], model, cwd=tmp_path)
    assert r["steps"][0] == OK and r["steps"][1] != OK
    assert (r["live"], r["after_reset"], r["after_free"]) == (1, 1, 0)
