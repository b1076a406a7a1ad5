"""The SoftLayer's lazy surface outputs through the FMI interface, in a child process whose layer is made to
give a non-finite normal force: the step (which copies no surface array) is fmi2OK, but reading the surface
is fmi2Error naming the node, never a non-finite value with fmi2OK; the other outputs read on, and the
surface reads again once the layer is finite."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
from fmpy import extract

pytestmark = pytest.mark.slow       # the FMU runs in a child process

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fmu"))
from fmu_helpers import ERROR, OK, run_child  # noqa: E402

CHILD = r"""
sys.path.insert(0, str(Path(sys.argv[1]) / "resources"))    # the FMU's own copy of softlayer, patched here:
from softroll_fmu_softlayer.softlayer.dynamics import LayerStepper    # its slave imports this very module

original, broken = LayerStepper.top_normal_force, [False]

def normal_force(stepper):
    values = original.fget(stepper)
    if broken[0]:
        values[4] = math.nan
    return values

LayerStepper.top_normal_force = property(normal_force)
s = Slave(Path(sys.argv[1]), "softlayer")
s.initialize()
s.set_many({"contact.x": 0.1, "contact.y": 0.0548, "contact.v_x": 0.05, "contact.omega": -1.0})
surface = [s.vars[f"surface.{q}[{i}]"].valueReference for q in ("uy", "Fn") for i in (1, 5)]
out = {"step": s.step(1e-4), "good": s.record(s.fmu.getReal, surface)}
broken[0] = True
out["broken_step"] = s.step(1e-4)
out["broken_read"] = s.record(s.fmu.getReal, surface)
out["wrench"] = s.record(s.fmu.getReal, [s.vars["contact.F_y"].valueReference])
out["wrench_value"] = s.get("contact.F_y")
broken[0] = False
out["read_again"] = s.record(s.fmu.getReal, surface)
out["values_again"] = list(s.fmu.getReal(surface))
emit(out)
"""


def test_a_non_finite_lazy_output_is_an_error_of_its_read(fmu_dir, tmp_path):
    folder = extract(str(fmu_dir / "SoftLayer.fmu"), str(tmp_path / "SoftLayer"))
    r = run_child(CHILD, folder, cwd=tmp_path)
    assert r["step"] == OK and r["good"][0] == OK
    assert r["broken_step"] == OK                                # the step copies no surface array
    status, log = r["broken_read"]
    assert status == ERROR and "gave non-finite surface.Fn[5] = nan" in log, log
    assert r["wrench"][0] == OK and math.isfinite(r["wrench_value"][0])
    assert r["read_again"][0] == OK and all(math.isfinite(v) for v in r["values_again"])
