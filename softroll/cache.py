"""The on-disk cache of the monolithic reference: each configuration runs once, then it is reloaded.

:func:`cached_reference` keys a run by a hash of every parameter of its :class:`RollConfig` and of the
reference's code (:func:`config_key`), so a changed parameter or solver never reuses an old run.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
from pathlib import Path

import numpy as np

from .output import error_text
from .results import EnergyAccount, RollResult, Snapshot
from .run_reference import run_reference
from .scenarios import RollConfig

__all__ = ["cache_dir", "cached_reference", "config_key"]

_SNAPSHOT_FIELDS = ("x", "ux", "uy", "Fn", "Ft", "pose")
_log = logging.getLogger("softroll.cache")


def cache_dir() -> Path:
    """Where the reference runs are cached: $SOFTROLL_CACHE, else $XDG_CACHE_HOME/softroll or ~/.cache/softroll."""
    if os.environ.get("SOFTROLL_CACHE"):
        return Path(os.environ["SOFTROLL_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "softroll"


def _code_digest() -> str:
    """Digest of the code the reference runs (softlayer, disc, controller, the reference itself)."""
    from softroll import controller
    from softroll import disc
    from softroll import softlayer
    h = hashlib.sha256()
    files = [Path(__file__).with_name(n) for n in ("monolithic.py", "run_reference.py", "scenarios.py",
                                                   "series.py", "results.py")]
    for package in (softlayer, disc, controller):
        files += sorted(Path(package.__file__).parent.rglob("*.py"))
    for path in files:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


def config_key(config: RollConfig) -> str:
    """Cache key [hex]: a hash of every parameter of ``config`` and of the reference's code."""
    params = json.dumps(dataclasses.asdict(config), sort_keys=True, default=repr)
    return hashlib.sha256((params + _code_digest()).encode()).hexdigest()[:20]


def _save(result: RollResult, path: Path) -> None:
    """Write ``result`` to ``path`` (npz) through a temporary file, so that a reader never sees half of it."""
    from .output import replacing

    arrays = {f"series/{k}": np.asarray(v, dtype=float) for k, v in result.series.items()}
    for group, snaps in (("snapshot", result.snapshots), ("frame", result.frames)):
        arrays[f"{group}/t"] = np.array([s.t for s in snaps], dtype=float)
        for name in _SNAPSHOT_FIELDS:
            arrays[f"{group}/{name}"] = np.array([getattr(s, name) for s in snaps], dtype=float)
    meta = {"energy": dataclasses.asdict(result.energy), "wall_s": result.wall_s, "steps": result.steps,
            "engine": result.engine}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with replacing(path) as tmp:
        np.savez_compressed(tmp, **arrays)


def _snapshots(data, group: str) -> list[Snapshot]:
    """The snapshots of ``group``; each npz member is decompressed once (indexing ``data[key]`` decompresses
    the whole member every time), and each snapshot's arrays are rows of those members."""
    if f"{group}/t" not in data.files:
        return []
    times = data[f"{group}/t"]
    if not len(times):
        return []
    columns = [data[f"{group}/{name}"] for name in _SNAPSHOT_FIELDS]
    if any(c.ndim != 2 or len(c) != len(times) for c in columns):
        raise ValueError(f"{group}: arrays of {[c.shape for c in columns]} for {len(times)} times")
    return [Snapshot(float(t), *(c[k] for c in columns)) for k, t in enumerate(times)]


def _load(config: RollConfig, path: Path) -> RollResult:
    """The cached run at ``path``; ValueError, KeyError, OSError, zipfile.BadZipFile, EOFError or zlib.error
    (among others) where the file is damaged."""
    with np.load(path) as data:
        meta = json.loads(bytes(data["meta"]).decode())
        series = {key.split("/", 1)[1]: data[key] for key in data.files if key.startswith("series/")}
        snapshots, frames = _snapshots(data, "snapshot"), _snapshots(data, "frame")
    if "t" not in series or any(v.shape != series["t"].shape for v in series.values()):
        raise ValueError("the series have different lengths")
    return RollResult(config=config, series=series, snapshots=snapshots, frames=frames,
                      energy=EnergyAccount(**meta["energy"]), wall_s=meta["wall_s"], steps=meta["steps"],
                      engine=meta["engine"], cached=True, cache_file=str(path))


def cached_reference(config: RollConfig, cache_dir: str | Path, progress=None) -> RollResult:
    """The monolithic reference of ``config``: loaded from ``cache_dir/reference_<key>.npz`` if there
    (``cached`` is True), else run with :func:`run_reference` and stored there.

    The key (:func:`config_key`) hashes every parameter and the reference's code, so a changed parameter or
    a changed solver never reuses an old run. ``wall_s`` is the wall time of the run that filled the cache.
    """
    cache_dir = Path(cache_dir)
    path = cache_dir / f"reference_{config_key(config)}.npz"
    if path.is_file():
        try:
            return _load(config, path)
        except Exception as exc:              # noqa: BLE001 - whatever a damaged file raises, it is recomputed
            _log.warning("cache file %s is damaged (%s); recomputing the reference", path, error_text(exc))
            with contextlib.suppress(OSError):
                path.unlink(missing_ok=True)
    result = run_reference(config, progress)
    try:
        _save(result, path)
    except OSError as exc:
        _log.warning("cannot write the cache file %s (%s); the reference is not cached", path, exc)
        return result
    result.cache_file = str(path)
    return result
