"""OMSimulator 3 runs the project's SSP from its command line: Case 2 for 2 s, starting at the equilibrium, as
softroll's Gauss-Seidel at the same step (OMSimulator's fixed-step master ``oms-ma``), and close to the
monolithic reference.

OMSimulator cannot be pip-installed offline (its sdist downloads a binary); it was built from source
(OpenModelica/OMSimulator v3.0.0-114-gacb56d9d with OMSimulator-3rdParty 1168b8e). The test looks for its CLI
at $OMSIMULATOR, on PATH, or in /opt/omsimulator/bin, and is skipped, saying so, where there is none."""
from __future__ import annotations

import csv
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from softroll.fmus import SSP_FILE
from softroll.run_cosim import run_cosim
from softroll.run_reference import run_reference
from softroll.scenarios import FMU_STEP, RollConfig

pytestmark = pytest.mark.slow


def _omsimulator() -> str | None:
    for candidate in (os.environ.get("OMSIMULATOR"), shutil.which("OMSimulator"), "/opt/omsimulator/bin/OMSimulator"):
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return candidate
    return None


def test_omsimulator_runs_case2_from_the_ssp_as_softrolls_gauss_seidel(fmu_dir, tmp_path):
    cli = _omsimulator()
    if cli is None:
        pytest.skip("no OMSimulator CLI ($OMSIMULATOR, PATH, /opt/omsimulator/bin): it builds from source only")
    shutil.copy(fmu_dir / SSP_FILE, tmp_path / SSP_FILE)
    run = subprocess.run([cli, SSP_FILE, "--stopTime=2", "--resultFile=result.csv"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, (run.stdout + run.stderr)[-3000:]
    assert "error" not in (run.stdout + run.stderr).lower(), (run.stdout + run.stderr)[-3000:]
    with open(tmp_path / "result.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    prefix = "SoftContactRolling.SoftContactRolling."           # OMSimulator's model and root system names
    t = np.array([float(r["time"]) for r in rows])
    last = len(t) - 1 - np.unique(t[::-1], return_index=True)[1]  # the last row of each time (events repeat it)
    t, values = t[last], {q: np.array([float(rows[k][prefix + q]) for k in last])
                          for q in ("disc.contact.x", "disc.contact.theta", "softlayer.contact.F_y")}
    config = RollConfig()
    assert values["softlayer.contact.F_y"][0] == pytest.approx(config.disc.weight, rel=1e-9)   # the equilibrium
    ours = run_cosim(config, "gauss-seidel", FMU_STEP, fmu_dir=fmu_dir).series
    reference = run_reference(config).series
    travel = config.travel
    x = values["disc.contact.x"]
    assert np.max(np.abs(x - np.interp(t, ours["t"], ours["x"]))) <= 1e-5 * travel
    assert np.max(np.abs(x - np.interp(t, reference["t"], reference["x"]))) <= 1e-4 * travel
    assert values["disc.contact.theta"][-1] == pytest.approx(ours["theta"][-1], abs=1e-5)
