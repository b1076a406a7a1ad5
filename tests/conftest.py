"""Fixtures shared by the whole suite: softroll's FMUs, built once per test session into a temporary
folder (never into the repository's dist/), and pointed to by $SOFTROLL_FMU_DIR for the CLI; and the
small test FMUs of the generic master (``tests/cosim/fmus/``). Children of the tests get SIGINT at its
default, however pytest was started."""
from __future__ import annotations

import signal
from pathlib import Path

import pytest
from pythonfmu.builder import FmuBuilder

from softroll.build import build_all


def pytest_configure(config) -> None:
    """SIGINT at Python's default in this process, so that every child a test starts gets it at its default: a
    process started in the background (``nohup``, ``&``) inherits SIGINT ignored, and its children with it (a
    handler, unlike SIG_IGN, is reset to the default at exec)."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


#: the test FMUs of the generic master: model name -> slave script in tests/cosim/fmus/
TEST_FMU_DIR = Path(__file__).parent / "cosim" / "fmus"
TEST_FMU_SOURCES = {"PointMass": "point_mass.py", "SpringDamper": "spring_damper.py",
                    "KinematicNode": "kinematic_node.py"}


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Folder holding the freshly built FMUs and system files."""
    out = tmp_path_factory.mktemp("fmu")
    build_all(out, log=None)
    return out


@pytest.fixture
def softroll_env(fmu_dir, tmp_path, monkeypatch) -> Path:
    """The CLI's environment: the session's FMUs ($SOFTROLL_FMU_DIR) and a reference cache of the test's
    own ($SOFTROLL_CACHE, returned)."""
    cache = tmp_path / "softroll_cache"
    monkeypatch.setenv("SOFTROLL_FMU_DIR", str(fmu_dir))
    monkeypatch.setenv("SOFTROLL_CACHE", str(cache))
    return cache


@pytest.fixture(scope="session")
def other_python(tmp_path_factory):
    """``make(version, *packages)``: a venv of CPython ``version`` ("3.12") with ``packages`` pip-installed,
    made once per session for each (version, packages) and shared by the tests that ask for it; the venv's
    folder. Skips, naming the version, where that CPython is absent."""
    import subprocess

    from pythons import interpreter

    made: dict[tuple, Path] = {}

    def make(version: str, *packages: str) -> Path:
        key = (version, *sorted(packages))
        if key not in made:
            python = interpreter(version)
            if python is None:
                pytest.skip(f"no CPython {version} on PATH or in pyenv")
            venv = tmp_path_factory.mktemp(f"venv{version}")
            subprocess.run([python, "-m", "venv", str(venv)], check=True, timeout=120)
            if packages:
                install = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", *packages],
                                         capture_output=True, text=True, timeout=900)
                assert install.returncode == 0, install.stderr[-3000:]
            made[key] = venv
        return made[key]

    return make


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> dict[str, Path]:
    """The test FMUs of ``tests/cosim/fmus/`` (PointMass, SpringDamper, KinematicNode; they depend on nothing
    but pythonfmu), built once per session with canGetAndSetFMUstate: model name -> .fmu path."""
    dest = tmp_path_factory.mktemp("fmus")
    return {name: Path(FmuBuilder.build_FMU(TEST_FMU_DIR / script, dest=dest,
                                            project_files=[TEST_FMU_DIR / "fmi_units.py"],
                                            canGetAndSetFMUstate=True))
            for name, script in TEST_FMU_SOURCES.items()}


@pytest.fixture(scope="session")
def trajectory_round_off():
    """``bound(travel, duration, order=0, start=0.0)``: how far d^order x_d / dt^order (order 0 to 3) of a rest-to-rest move
    (``controller.trajectory``) may lie from the closed form ``start + travel (35 u^4 - 84 u^5 + 70 u^6 - 20 u^7)``
    through round-off, anywhere on the move [m/s^order]. Its coefficients c come from an 8x8 LAPACK solve (LU with
    partial pivoting: backward stable, |dA| <= 3n u |L||U|, u = eps / 2), so its value at tau errs by at most
    3n u |v(tau)^T A^-1| |L||U| |c| (the value's componentwise condition: at most 2.8e3 for s and 7.8e3 for s', where
    np.linalg.cond(A) = 4.8e4 bounds the coefficients themselves); Horner and the closed form add at most 2(n - 1) u
    times the sum of the terms' magnitudes each, and the offset ``start`` two ulps. The higher derivatives' factors
    follow in the same way."""
    import math

    import numpy as np
    import scipy.linalg

    eps, n = np.finfo(float).eps, 8
    a = np.array([[math.perm(k, j) * tau ** (k - j) if k >= j else 0.0 for k in range(n)]
                  for tau in (0.0, 1.0) for j in range(4)])
    c = np.array([0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0])
    p, l, u = scipy.linalg.lu(a)
    lu_c = np.abs(p @ l) @ np.abs(u) @ np.abs(c)
    taus = np.linspace(0.0, 1.0, 1001)
    factor = {}
    for order in range(4):
        v = np.array([[math.perm(k, order) * t ** (k - order) if k >= order else 0.0 for k in range(n)] for t in taus])
        solve = 3 * n * (eps / 2) * (np.abs(v @ np.linalg.inv(a)) @ lu_c)
        evaluation = 2 * 2 * (n - 1) * (eps / 2) * (np.abs(v) @ np.abs(c))
        factor[order] = float(np.max(solve + evaluation))

    def bound(travel: float, duration: float, order: int = 0, start: float = 0.0) -> float:
        offset = 2 * eps * (abs(start) + abs(travel)) if order == 0 else 0.0
        return factor[order] * abs(travel) / duration**order + offset

    return bound
