"""Fixtures of the FMU tests: each FMU of the session's ``fmu_dir`` (tests/conftest.py) extracted once, and
a factory of instances addressed by variable names."""
from __future__ import annotations

from pathlib import Path

import pytest
from fmpy import extract

from fmu_helpers import Slave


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
        slave = Slave(unzipped[model], instance or f"{model.lower()}{len(opened)}")
        opened.append(slave)
        return slave

    yield factory
    for slave in opened:
        slave.close()
