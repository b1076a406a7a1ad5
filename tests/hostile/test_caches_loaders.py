"""Hostile files for the caches and loaders: damaged reference-cache entries, SSP archives that would escape
their folder or fill the disk, XML files with missing or malformed attributes, and the writers' guarantees
(strict JSON, no half-written file)."""
from __future__ import annotations

import gc
import json
import logging
import os
import struct
import subprocess
import sys
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from softroll.cosim import SystemDefinitionError, read_osp, read_osp_model_description, read_ssp, read_ssv
from softroll.cosim.ssp import MAX_EXTRACT_BYTES
from softroll.cache import _load, _save, cached_reference, config_key
from softroll.fmus import SSP_FILE
from softroll.output import dumps, replacing, write_json
from softroll.results import EnergyAccount, RollResult, Snapshot
from softroll.scenarios import RollConfig

SHORT = RollConfig(stop_time=0.05)
SSD_NS = 'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"'


# ------------------------------------------------------------------------------------ the reference cache
@pytest.fixture(scope="module")
def short_entry(tmp_path_factory) -> bytes:
    """The bytes of a valid cache entry of SHORT."""
    folder = tmp_path_factory.mktemp("cache")
    return Path(cached_reference(SHORT, folder).cache_file).read_bytes()


def _valid_but_inconsistent(path: Path) -> None:
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["frame/Fn"] = arrays["frame/Fn"][:-1]                         # one frame short
    np.savez_compressed(path, **arrays)


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty", "inconsistent"])
def test_a_damaged_cache_entry_is_reported_in_one_line_and_recomputed(damage, short_entry, tmp_path, caplog):
    entry = tmp_path / f"reference_{config_key(SHORT)}.npz"
    entry.write_bytes(short_entry)
    if damage == "truncated":
        entry.write_bytes(short_entry[: len(short_entry) // 2])
    elif damage == "garbage":
        entry.write_bytes(os.urandom(len(short_entry)))
    elif damage == "empty":
        entry.write_bytes(b"")
    else:
        _valid_but_inconsistent(entry)
    with caplog.at_level(logging.WARNING, logger="softroll.cache"):
        result = cached_reference(SHORT, tmp_path)
    assert not result.cached and result.cache_file == str(entry)
    [record] = caplog.records
    assert record.name == "softroll.cache" and "\n" not in record.getMessage()
    assert f"cache file {entry} is damaged" in record.getMessage()
    again = cached_reference(SHORT, tmp_path)                        # repaired
    assert again.cached and np.array_equal(again.series["x"], result.series["x"])
    assert not [p.name for p in tmp_path.iterdir() if ".part" in p.name]


def test_an_unwritable_cache_is_reported_and_the_run_goes_on(tmp_path, caplog):
    blocker = tmp_path / "cache"
    blocker.write_text("a file where the cache folder should be")
    with caplog.at_level(logging.WARNING, logger="softroll.cache"):
        result = cached_reference(SHORT, blocker)
    assert not result.cached and result.cache_file is None
    assert "cannot write the cache file" in caplog.text


def _synthetic(n_frames: int, n_top: int = 201, n_steps: int = 2000) -> RollResult:
    rng = np.random.default_rng(1)
    frames = [Snapshot(k * 0.04, *(rng.standard_normal(n_top) for _ in range(5)), rng.standard_normal(3))
              for k in range(n_frames)]
    series = {name: rng.standard_normal(n_steps) for name in ("t", "x", "y", "theta", "sinkage")}
    return RollResult(RollConfig(), series, frames[:3], frames, EnergyAccount(*(1.0,) * 8), 1.0, n_steps)


def test_loading_a_cached_reference_takes_memory_linear_in_its_length(tmp_path):
    # 400 frames of 201 nodes: 3.2 MB of frame data. Indexing the npz member per frame decompressed the whole
    # member each time and kept it alive through the row: 400 x 6 members, gigabytes
    result = _synthetic(400)
    path = tmp_path / "long.npz"
    _save(result, path)
    raw = 400 * 201 * 5 * 8
    tracemalloc.start()
    try:
        loaded = _load(result.config, path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 3 * raw, peak
    assert len(loaded.frames) == 400 and np.array_equal(loaded.frames[-1].Fn, result.frames[-1].Fn)
    assert loaded.frames[0].Fn.base is loaded.frames[-1].Fn.base          # rows of one array, read once


# ------------------------------------------------------------------------------------------ SSP archives
def _archive(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def _claim_size(path: Path, member: str, size: int) -> None:
    """Patch the central directory so that ``member`` claims ``size`` bytes uncompressed (a zip bomb's
    header, without writing gigabytes)."""
    data = bytearray(path.read_bytes())
    at = data.find(b"PK\x01\x02")
    while at >= 0:
        name_len = struct.unpack_from("<H", data, at + 28)[0]
        if data[at + 46:at + 46 + name_len].decode() == member:
            struct.pack_into("<I", data, at + 24, size)
        at = data.find(b"PK\x01\x02", at + 4)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("member", ["../escaped.txt", "resources/../../escaped.txt", "/tmp/escaped_softroll.txt"])
def test_an_ssp_member_that_would_leave_its_folder_is_refused(member, tmp_path):
    archive = _archive(tmp_path / "evil.ssp", {"SystemStructure.ssd": b"<x/>", member: b"pwned"})
    unpack = tmp_path / "unpack" / "here"
    with pytest.raises(SystemDefinitionError, match=rf"{archive}: member '{member}' would be extracted outside"):
        read_ssp(archive, extract_dir=unpack)
    assert not (tmp_path / "unpack" / "escaped.txt").exists() and not (tmp_path / "escaped.txt").exists()
    assert not unpack.exists() or not any(unpack.iterdir())


def test_an_ssp_with_a_huge_member_is_refused_before_extraction(tmp_path):
    archive = _archive(tmp_path / "bomb.ssp", {"SystemStructure.ssd": b"<x/>", "resources/big.bin": b"\0" * 1000})
    _claim_size(archive, "resources/big.bin", 0xFFFFFFF0)                    # 4 GiB, over the default limit
    assert zipfile.ZipFile(archive).getinfo("resources/big.bin").file_size > MAX_EXTRACT_BYTES
    unpack = tmp_path / "unpack"
    with pytest.raises(SystemDefinitionError, match=rf"{archive}: its members hold \d+ bytes, more than the limit"):
        read_ssp(archive, extract_dir=unpack)
    assert not unpack.exists() or not any(unpack.iterdir())
    small = _archive(tmp_path / "small.ssp", {"SystemStructure.ssd": b"<x/>", "resources/a.bin": b"\0" * 5000})
    with pytest.raises(SystemDefinitionError, match="more than the limit of 4096 bytes"):
        read_ssp(small, extract_dir=tmp_path / "small", max_bytes=4096)


def test_read_ssp_without_a_folder_leaves_no_temporary_folder(fmu_dir, tmp_path):
    temp = tmp_path / "tmp"
    temp.mkdir()
    script = ("import sys, tempfile; from softroll.cosim import read_ssp\n"
              "for _ in range(3): system = read_ssp(sys.argv[1])\n"
              "assert all(c.fmu.is_file() for c in system.components.values())\n"
              "try: read_ssp(sys.argv[2])\nexcept ValueError: pass\n")
    bad = _archive(tmp_path / "bad.ssp", {"SystemStructure.ssd": b"<not-an-ssd/>"})
    run = subprocess.run([sys.executable, "-c", script, str(fmu_dir / SSP_FILE), str(bad)], capture_output=True,
                         text=True, timeout=120, env={**os.environ, "TMPDIR": str(temp)})
    assert run.returncode == 0, run.stderr
    assert list(temp.iterdir()) == []


def test_the_temporary_folder_of_read_ssp_goes_with_its_system(fmu_dir):
    system = read_ssp(fmu_dir / SSP_FILE)
    folder = next(iter(system.components.values())).fmu.parent.parent
    assert folder.name.startswith("cosim_ssp_") and folder.is_dir()
    del system
    gc.collect()
    assert not folder.exists()


# ------------------------------------------------------------------------------------- XML attributes
def _ssd(elements: str, extra: str = "") -> str:
    return (f'<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="s"><ssd:System name="s">'
            f"<ssd:Elements>{elements}</ssd:Elements></ssd:System>{extra}</ssd:SystemStructureDescription>")


@pytest.mark.parametrize("name, text, element, attribute", [
    ("no_source.ssd", _ssd('<ssd:Component name="disc"/>'), '<Component name="disc">', "source"),
    ("no_name.ssd", _ssd('<ssd:Component source="Disc.fmu"/>'), "<Component>", "name"),
    ("bad_start.ssd", _ssd("", '<ssd:DefaultExperiment startTime="soon"/>'), "<DefaultExperiment>", "startTime"),
    ("no_value.ssv", '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
                     'name="p"><ssv:Parameters><ssv:Parameter name="m"><ssv:Real/></ssv:Parameter>'
                     "</ssv:Parameters></ssv:ParameterSet>", "<Real>", "value"),
    ("bad_value.ssv", '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
                      'name="p"><ssv:Parameters><ssv:Parameter name="m"><ssv:Real value="heavy"/></ssv:Parameter>'
                      "</ssv:Parameters></ssv:ParameterSet>", "<Real>", "value"),
    ("OspSystemStructure.xml", '<OspSystemStructure><Simulators><Simulator source="Disc.fmu"/></Simulators>'
                               "</OspSystemStructure>", "<Simulator>", "name"),
    ("osp_initial.xml", '<OspSystemStructure><Simulators><Simulator name="disc" source="Disc.fmu"><InitialValues>'
                        '<InitialValue><Real value="1"/></InitialValue></InitialValues></Simulator></Simulators>'
                        "</OspSystemStructure>", "<InitialValue>", "variable"),
    ("osp_time.xml", "<OspSystemStructure><StartTime>noon</StartTime></OspSystemStructure>", "<StartTime>", None),
    ("md.xml", "<OspModelDescription><VariableGroups><Force><Variable ref='F'/></Force></VariableGroups>"
               "</OspModelDescription>", "<Force>", "name"),
])
def test_a_missing_or_malformed_attribute_names_the_file_the_element_and_the_attribute(name, text, element,
                                                                                        attribute, tmp_path):
    path = tmp_path / name
    path.write_text(text)
    reader = {".ssd": read_ssp, ".ssv": read_ssv}.get(path.suffix, read_osp)
    reader = read_osp_model_description if name == "md.xml" else reader
    with pytest.raises(SystemDefinitionError) as error:
        reader(path)
    message = str(error.value)
    what = "is not a number" if attribute is None else f"'{attribute}'"          # None: the element's text
    assert message.startswith(f"{path}: ") and element in message and what in message, message


def test_a_system_error_from_an_ssd_names_the_file(tmp_path):
    path = tmp_path / "dots.ssd"
    path.write_text(_ssd('<ssd:Component name="a.b" source="Disc.fmu"/>'))
    with pytest.raises(SystemDefinitionError, match=rf"^{path}: component name must be non-empty and contain no '.'"):
        read_ssp(path)


# ------------------------------------------------------------------------------------------ the writers
def test_json_is_strict_non_finite_numbers_are_null(tmp_path, capsys):
    data = {"nan": float("nan"), "inf": np.inf, "list": [1.0, -np.inf], "array": np.array([np.nan, 2.0]),
            "path": tmp_path}
    expected = {"nan": None, "inf": None, "list": [1.0, None], "array": [None, 2.0], "path": str(tmp_path)}
    assert json.loads(dumps(data)) == expected
    write_json(data, tmp_path / "sub" / "x.json")
    text = (tmp_path / "sub" / "x.json").read_text()
    assert "NaN" not in text and "Infinity" not in text and json.loads(text) == expected
    write_json(data, "-")
    assert json.loads(capsys.readouterr().out) == expected


def test_a_failed_write_leaves_the_old_file_and_no_temporary_one(tmp_path):
    target = tmp_path / "summary.json"
    target.write_text("old\n")
    with pytest.raises(KeyboardInterrupt):
        with replacing(target) as tmp:
            tmp.write_text("half of the ne")
            raise KeyboardInterrupt
    assert target.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["summary.json"]
