"""Ecos (``ecospy``, NTNU's co-simulation engine) runs the project's SSP: Case 2 for 2 s at 0.5 ms, starting at
the equilibrium, as softroll's Jacobi at that step (Ecos's fixed-step algorithm holds the inputs over a step),
and ending where libcosim and OMSimulator end.

``ecospy`` is pip-installed into a venv of its own; its library needs the system's oneTBB (``libtbb.so.12``,
Debian's ``libtbb12``), and the test is skipped, saying so, where it cannot load. Slow: a venv is installed."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from softroll.fmus import SSP_FILE
from softroll.run_cosim import run_cosim
from softroll.run_reference import run_reference
from softroll.scenarios import FMU_STEP, RollConfig

pytestmark = pytest.mark.slow

#: the host: Ecos on the SSP, its fixed step FMU_STEP, x and theta of the disc every 10 ms
ECOS = r"""
import json, sys
from ecospy import EcosSimulation
simulation = EcosSimulation(step_size=float(sys.argv[2]), ssp_path=sys.argv[1])
simulation.init()
rows = [(0.0, simulation.get_real("softlayer::contact.F_y"), simulation.get_real("disc::contact.x"), 0.0)]
for k in range(1, 201):
    simulation.step_until(k * 0.01)
    rows.append((simulation.get_time(), None, simulation.get_real("disc::contact.x"),
                 simulation.get_real("disc::contact.theta")))
simulation.terminate()
simulation.free()
print(json.dumps(rows))
"""


@pytest.fixture(scope="module")
def ecos_python(tmp_path_factory) -> str:
    venv = tmp_path_factory.mktemp("ecos") / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    python = str(venv / "bin" / "python")
    install = subprocess.run([python, "-m", "pip", "install", "--quiet", "ecospy"], capture_output=True, text=True,
                             timeout=900)
    if install.returncode != 0:
        pytest.skip(f"ecospy could not be installed: {install.stderr.strip().splitlines()[-1:]}")
    probe = subprocess.run([python, "-c", "import ecospy"], capture_output=True, text=True, timeout=120)
    if probe.returncode != 0:
        pytest.skip(f"ecospy does not load here: {probe.stderr.strip().splitlines()[-1]}")
    return python


def test_ecos_runs_case2_from_the_ssp(ecos_python, fmu_dir, tmp_path):
    run = subprocess.run([ecos_python, "-c", ECOS, str(fmu_dir / SSP_FILE), repr(FMU_STEP)], capture_output=True,
                         text=True, timeout=600, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    rows = json.loads(run.stdout.splitlines()[-1])
    config = RollConfig()
    assert rows[0][1] == pytest.approx(config.disc.weight, rel=1e-9)               # starts at the equilibrium
    t, x = np.array([r[0] for r in rows]), np.array([r[2] for r in rows])     # Ecos's own times (on its grid)
    jacobi = run_cosim(config, "jacobi", FMU_STEP, fmu_dir=fmu_dir).series
    assert np.max(np.abs(x - np.interp(t, jacobi["t"], jacobi["x"]))) <= 2e-5 * config.travel
    reference = run_reference(config).series                                  # Jacobi's own error at 0.5 ms
    assert np.max(np.abs(x - np.interp(t, reference["t"], reference["x"]))) <= 2e-3 * config.travel
    assert x[-1] == pytest.approx(0.17500002, abs=1e-8) and rows[-1][3] == pytest.approx(-2.010234, abs=1e-6)
