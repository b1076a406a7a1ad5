"""The on-disk cache of the monolithic reference: each configuration runs once, then it is reloaded.

:func:`cached_reference` keys a run by a hash of every parameter of its :class:`RollConfig` and of the
reference's code (:func:`config_key`), so a changed parameter or solver never reuses an old run.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from .results import EnergyAccount, RollResult, Snapshot
from .run_reference import run_reference
from .scenarios import RollConfig

__all__ = ["cache_dir", "cached_reference", "config_key"]

_SNAPSHOT_FIELDS = ("x", "ux", "uy", "Fn", "Ft", "pose")


def cache_dir() -> Path:
    """Where the reference runs are cached: $SOFTROLL_CACHE, else $XDG_CACHE_HOME/softroll or ~/.cache/softroll."""
    if os.environ.get("SOFTROLL_CACHE"):
        return Path(os.environ["SOFTROLL_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "softroll"


def _code_digest() -> str:
    """Digest of the code the reference runs (softlayer, disc, controller, the reference itself)."""
    import controller
    import disc
    import softlayer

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
    arrays = {f"series/{k}": np.asarray(v, dtype=float) for k, v in result.series.items()}
    for group, snaps in (("snapshot", result.snapshots), ("frame", result.frames)):
        arrays[f"{group}/t"] = np.array([s.t for s in snaps], dtype=float)
        for name in _SNAPSHOT_FIELDS:
            arrays[f"{group}/{name}"] = np.array([getattr(s, name) for s in snaps], dtype=float)
    meta = {"energy": dataclasses.asdict(result.energy), "wall_s": result.wall_s, "steps": result.steps,
            "engine": result.engine}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    tmp = path.with_name(path.name + ".part.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def _snapshots(data, group: str) -> list[Snapshot]:
    if f"{group}/t" not in data:
        return []
    return [Snapshot(float(t), *(data[f"{group}/{name}"][k] for name in _SNAPSHOT_FIELDS))
            for k, t in enumerate(data[f"{group}/t"])]


def _load(config: RollConfig, path: Path) -> RollResult:
    with np.load(path) as data:
        meta = json.loads(bytes(data["meta"]).decode())
        series = {key.split("/", 1)[1]: data[key] for key in data.files if key.startswith("series/")}
        snapshots, frames = _snapshots(data, "snapshot"), _snapshots(data, "frame")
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
        except (OSError, ValueError, KeyError, TypeError):
            path.unlink(missing_ok=True)          # a damaged entry is recomputed
    result = run_reference(config, progress)
    cache_dir.mkdir(parents=True, exist_ok=True)
    _save(result, path)
    result.cache_file = str(path)
    return result
