"""Errors of a Case 2 co-simulation against the monolithic reference, and a disc cache of the reference.

``compare(cosim, ref)`` returns the issue's error measures (all relative, [-]); the reference is
interpolated linearly onto the co-simulation's times where the grids differ. ``cached_reference(config,
cache_dir)`` runs the reference once per configuration (and reference code) and reloads it afterwards.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from .roll import RollResult, Snapshot, run_reference
from .scenarios import RollConfig

__all__ = ["ERROR_KEYS", "cached_reference", "compare", "config_key"]

#: the keys of :func:`compare`
ERROR_KEYS = ("x_rel", "sinkage_rel", "theta_rel", "Lz_rel", "px_rel", "contact_force_rel")
_SNAPSHOT_FIELDS = ("x", "ux", "uy", "Fn", "Ft", "pose")


def _on(ref: RollResult, name: str, t: np.ndarray) -> np.ndarray:
    """Reference column ``name`` at times ``t`` [s] (linear interpolation where the grids differ)."""
    t_ref, values = np.asarray(ref.series["t"]), np.asarray(ref.series[name], dtype=float)
    if len(t_ref) == len(t) and np.allclose(t_ref, t, rtol=0, atol=1e-12):
        return values
    return np.interp(t, t_ref, values)


def _max_error(cosim: RollResult, ref: RollResult, name: str) -> float:
    t = np.asarray(cosim.series["t"])
    return float(np.max(np.abs(np.asarray(cosim.series[name], dtype=float) - _on(ref, name, t))))


def _ratio(error: float, scale: float) -> float:
    return error / scale if scale > 0 else (0.0 if error == 0 else float("inf"))


def _contact_force_error(cosim: RollResult, ref: RollResult) -> float:
    """Largest ||Fn - Fn_ref||_2 / ||Fn_ref||_2 over the snapshot times both runs have (NaN if none)."""
    by_time = {round(s.t, 9): s for s in ref.snapshots}
    errors = []
    for snap in cosim.snapshots:
        other = by_time.get(round(snap.t, 9))
        if other is None:
            continue
        fn, fn_ref = np.asarray(snap.Fn, float), np.asarray(other.Fn, float)
        if fn.shape != fn_ref.shape:
            raise ValueError(f"snapshot at t = {snap.t} s: {fn.size} top nodes against {fn_ref.size} in the reference")
        errors.append(_ratio(float(np.linalg.norm(fn - fn_ref)), float(np.linalg.norm(fn_ref))))
    return max(errors) if errors else float("nan")


def compare(cosim: RollResult, ref: RollResult) -> dict:
    """Relative errors [-] of ``cosim`` against the reference ``ref`` of the same configuration.

    Returns
    -------
    dict with exactly ERROR_KEYS:
    x_rel — max |x - x_ref| / |X_T| (X_T = travel; relative to the mean |x_ref| when X_T = 0);
    sinkage_rel — max |s - s_ref| / mean(s_ref);
    theta_rel, Lz_rel, px_rel — max |e - e_ref| / max |e_ref| of theta, L_z, p_x;
    contact_force_rel — largest over the common snapshot times of ||Fn - Fn_ref||_2 / ||Fn_ref||_2 over the
    top nodes (NaN without common snapshots).
    A zero scale gives 0 for a zero error and inf otherwise.
    """
    travel = abs(ref.config.travel)
    x_scale = travel if travel > 0 else float(np.mean(np.abs(ref.series["x"])))
    out = {
        "x_rel": _ratio(_max_error(cosim, ref, "x"), x_scale),
        "sinkage_rel": _ratio(_max_error(cosim, ref, "sinkage"), float(np.mean(ref.series["sinkage"]))),
    }
    for key, name in (("theta_rel", "theta"), ("Lz_rel", "L_z"), ("px_rel", "p_x")):
        out[key] = _ratio(_max_error(cosim, ref, name), float(np.max(np.abs(ref.series[name]))))
    out["contact_force_rel"] = _contact_force_error(cosim, ref)
    return out


# ---------------------------------------------------------------------------- the reference cache
def _code_digest() -> str:
    """Digest of the code the reference runs (softlayer, disc, controller, the reference itself)."""
    import controller
    import disc
    import softlayer

    h = hashlib.sha256()
    files = [Path(__file__).with_name(n) for n in ("reference.py", "roll.py", "scenarios.py")]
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
    for group, snaps in (("snapshot", result.snapshots), ("frame", getattr(result, "frames", []) or [])):
        arrays[f"{group}/t"] = np.array([s.t for s in snaps], dtype=float)
        for name in _SNAPSHOT_FIELDS:
            arrays[f"{group}/{name}"] = np.array([getattr(s, name) for s in snaps], dtype=float)
    meta = {"energy": {k: float(v) for k, v in result.energy.items()}, "wall_s": result.wall_s,
            "steps": result.steps, "engine": result.engine}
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
        kwargs = {"snapshots": _snapshots(data, "snapshot")}
        if "frames" in {f.name for f in dataclasses.fields(RollResult)}:
            kwargs["frames"] = _snapshots(data, "frame")
    return RollResult(config=config, series=series, energy=meta["energy"], wall_s=meta["wall_s"],
                      steps=meta["steps"], engine=meta["engine"], extra={"cached": True, "cache_file": str(path)},
                      **kwargs)


def cached_reference(config: RollConfig, cache_dir: str | Path, progress=None) -> RollResult:
    """The monolithic reference of ``config``: loaded from ``cache_dir/reference_<key>.npz`` if there
    (``extra["cached"]`` is True), else run with :func:`run_reference` and stored there.

    The key (:func:`config_key`) hashes every parameter and the reference's code, so a changed parameter or
    a changed solver never reuses an old run. ``wall_s`` is the wall time of the run that filled the cache.
    """
    cache_dir = Path(cache_dir)
    path = cache_dir / f"reference_{config_key(config)}.npz"
    if path.is_file():
        try:
            return _load(config, path)
        except (OSError, ValueError, KeyError):
            path.unlink(missing_ok=True)          # a damaged entry is recomputed
    result = run_reference(config, progress)
    cache_dir.mkdir(parents=True, exist_ok=True)
    _save(result, path)
    result.extra = {**result.extra, "cached": False, "cache_file": str(path)}
    return result
