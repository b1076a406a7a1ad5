"""Fixtures shared by the whole suite: softroll's FMUs, built once per test session into a temporary
folder (never into the repository's dist/), and pointed to by $SOFTROLL_FMU_DIR for the CLI; and the
small test FMUs of the generic master (``tests/cosim/fmus/``)."""
from __future__ import annotations

from pathlib import Path

import pytest
from pythonfmu.builder import FmuBuilder

from softroll.build import build_all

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
def fmus(tmp_path_factory) -> dict[str, Path]:
    """The test FMUs of ``tests/cosim/fmus/`` (PointMass, SpringDamper, KinematicNode; they depend on nothing
    but pythonfmu), built once per session with canGetAndSetFMUstate: model name -> .fmu path."""
    dest = tmp_path_factory.mktemp("fmus")
    return {name: Path(FmuBuilder.build_FMU(TEST_FMU_DIR / script, dest=dest,
                                            project_files=[TEST_FMU_DIR / "fmi_units.py"],
                                            canGetAndSetFMUstate=True))
            for name, script in TEST_FMU_SOURCES.items()}
