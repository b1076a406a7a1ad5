"""A SoftLayer FMU built under this interpreter (CPython 3.11) steps in fmpy under CPython 3.12 and 3.13 with its
compiled, stable-ABI kernel running (not the numpy fallback), and gives the same contact wrench as here.

Each host runs in a fresh venv of its own with fmpy, numpy and scipy (the ordinary FMU uses the host's Python
and its packages); an interpreter that is absent is skipped, with its name. Slow: the venvs are installed."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

#: the host: SoftLayer alone in fmpy, the disc rolling at the Case 2 start (inputs held), the kernel it ran
HOST = r"""
import json, sys
from fmpy import simulate_fmu
messages = []
result = simulate_fmu(sys.argv[1], stop_time=0.02, step_size=1e-3, output=["contact.F_x", "contact.F_y", "contact.tau"],
                      start_values={"contact.v_x": 0.05, "contact.omega": -1.0},
                      logger=lambda component, instance, status, category, message: messages.append(message))
kernel = sys.modules["softroll_fmu_softlayer.softlayer.kernel"]          # the FMU's own copy, in this process
print(json.dumps({"python": "%d.%d" % sys.version_info[:2], "kernel": kernel.NAME, "reason": kernel.REASON,
                  "wrench": [result[name].tolist() for name in ("contact.F_x", "contact.F_y", "contact.tau")],
                  "warnings": [m.decode(errors="replace") if isinstance(m, bytes) else str(m) for m in messages]}))
"""


def _host(python: str, fmu: Path, cwd: Path) -> dict:
    run = subprocess.run([python, "-c", HOST, str(fmu)], capture_output=True, text=True, timeout=300, cwd=cwd)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.splitlines()[-1])


@pytest.fixture(scope="module")
def here(fmu_dir, tmp_path_factory) -> dict:
    """The wrench in fmpy under this interpreter, the one that built the FMU."""
    return _host(sys.executable, fmu_dir / "SoftLayer.fmu", tmp_path_factory.mktemp("host"))


@pytest.mark.parametrize("version", ["3.12", "3.13"])
def test_a_softlayer_built_under_3_11_steps_in_fmpy_under_a_newer_python_with_its_compiled_kernel(
        version, here, fmu_dir, tmp_path, other_python):
    venv = other_python(version, "fmpy", "numpy", "scipy")
    assert here["kernel"] == "compiled", here["reason"]
    there = _host(str(venv / "bin" / "python"), fmu_dir / "SoftLayer.fmu", tmp_path)
    assert there["python"] == version
    assert there["kernel"] == "compiled", there["reason"]          # the abi3 build loads: no numpy fallback
    assert not any("kernel" in m for m in there["warnings"]), there["warnings"]
    for ours, theirs in zip(here["wrench"], there["wrench"]):
        assert theirs == pytest.approx(ours, rel=1e-9, abs=1e-9)
    assert min(here["wrench"][1]) > 40.0                           # the disc is carried: F_y near m g = 49 N
