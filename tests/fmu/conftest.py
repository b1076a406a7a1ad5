"""Fixtures of the FMU tests: the FMUs are built once per session into a temporary folder.

SoftLayer.fmu and the system files (SSP, OspSystemStructure.xml) need ``softlayer.dynamics``; without it
only Disc.fmu and Controller.fmu are built and the tests that need the layer are skipped.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from fmpy import extract

from build_fmu import build_all
from fmu_helpers import HAS_DYNAMICS, Slave


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Folder holding the freshly built FMUs (and, with softlayer.dynamics, the system files)."""
    out = tmp_path_factory.mktemp("fmu")
    build_all(out, models=None if HAS_DYNAMICS else ("Disc", "Controller"), log=None)
    return out


@pytest.fixture(scope="session")
def unzipped(fmu_dir, tmp_path_factory) -> dict[str, Path]:
    """Each built FMU extracted once: model name -> folder."""
    root = tmp_path_factory.mktemp("unzipped")
    return {fmu.stem: Path(extract(str(fmu), str(root / fmu.stem))) for fmu in sorted(fmu_dir.glob("*.fmu"))}


@pytest.fixture
def open_slave(unzipped):
    """Factory ``open_slave(model, instance=...)`` of Slave instances, all closed after the test."""
    opened: list[Slave] = []

    def factory(model: str, instance: str | None = None) -> Slave:
        if model not in unzipped:
            pytest.skip(f"{model}.fmu was not built (softlayer.dynamics missing)")
        slave = Slave(unzipped[model], instance or f"{model.lower()}{len(opened)}")
        opened.append(slave)
        return slave

    yield factory
    for slave in opened:
        slave.close()
