"""Errors of a Case 2 co-simulation against the monolithic reference.

``compare(cosim, ref)`` returns the error measures (all relative, [-]); the reference is interpolated
linearly onto the co-simulation's times where the grids differ.
"""
from __future__ import annotations

import numpy as np

from .results import RollResult, by_time

__all__ = ["ERROR_KEYS", "compare"]

#: the keys of :func:`compare`
ERROR_KEYS = ("x_rel", "sinkage_rel", "theta_rel", "Lz_rel", "px_rel", "contact_force_rel")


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
    reference = by_time(ref.snapshots)
    errors = []
    for snap in cosim.snapshots:
        other = reference.get(snap.t_ns)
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
