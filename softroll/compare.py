"""Errors of a Case 2 co-simulation against the monolithic reference.

``compare(cosim, ref)`` returns the error measures (relative, [-]); the reference is interpolated linearly
onto the co-simulation's times where the grids differ.

A relative error divides by a scale of the reference (the travel, the mean sinkage, max |theta_ref|, ...).
Where that scale is at round-off (:func:`at_roundoff`: below ROUNDOFF times the quantity's natural magnitude
of :func:`natural_scales`, e.g. max |theta_ref| of a disc at rest) the ratio measures noise: the relative
error is None and the absolute one (``compare(..., absolute=True)``, ABSOLUTE_KEYS, SI units) is the measure.
"""
from __future__ import annotations

import math

import numpy as np

from .results import RollResult, by_time

__all__ = ["ABSOLUTE_KEYS", "ABSOLUTE_UNITS", "ERROR_KEYS", "FORCE_KEYS", "ROUNDOFF", "at_roundoff", "compare",
           "format_error", "natural_scales", "nodal_force_errors", "wrench_error"]

#: the keys of :func:`compare`: relative errors [-]
ERROR_KEYS = ("x_rel", "sinkage_rel", "theta_rel", "Lz_rel", "px_rel", "contact_wrench_rel", "contact_wrench_mean_rel",
              "normal_force_rel", "tangential_force_rel")
#: the contact-force measures of :func:`compare` (a subset of ERROR_KEYS)
FORCE_KEYS = ("contact_wrench_rel", "contact_wrench_mean_rel", "normal_force_rel", "tangential_force_rel")
#: the absolute errors :func:`compare` adds with ``absolute=True``, one per relative error, and their units
ABSOLUTE_KEYS = tuple(k.replace("_rel", "_abs") for k in ERROR_KEYS)
ABSOLUTE_UNITS = dict(zip(ABSOLUTE_KEYS, ("m", "m", "rad", "kg m²/s", "kg m/s", "N", "N", "N", "N")))
#: a scale below ROUNDOFF times its natural magnitude is round-off (double precision resolves 1e-16 of it)
ROUNDOFF = 1e-9
#: what a None relative error means, in the report and the CLI's output
AT_REST = "reference at rest: absolute"


def natural_scales(config) -> dict[str, float]:
    """The natural magnitude of each quantity of a Case 2 run of ``config`` (a RollConfig), the yardstick of
    :func:`at_roundoff`: length R [m], angle 1 rad, speed v = max(sqrt(g R), |X_T| / T) [m/s], momentum m v,
    angular momentum I v / R, force max(m g, m v / T) [N], energy m (g R + v²) [J]."""
    disc = config.disc
    m, r, g = disc.mass, disc.radius, disc.gravity
    v = max(math.sqrt(g * r), abs(config.travel) / config.duration)
    return {"x": r, "sinkage": r, "theta": 1.0, "L_z": disc.inertia * v / r, "p_x": m * v,
            "contact_force": max(m * g, m * v / config.duration), "energy": m * (g * r + v * v)}


def at_roundoff(scale: float, natural: float) -> bool:
    """Whether ``scale`` is at round-off against its quantity's ``natural`` magnitude (so that a ratio to it
    measures noise)."""
    return abs(scale) <= ROUNDOFF * natural


def _on(ref: RollResult, name: str, t: np.ndarray) -> np.ndarray:
    """Reference column ``name`` at times ``t`` [s] (linear interpolation where the grids differ)."""
    t_ref, values = np.asarray(ref.series["t"]), np.asarray(ref.series[name], dtype=float)
    if len(t_ref) == len(t) and np.allclose(t_ref, t, rtol=0, atol=1e-12):
        return values
    return np.interp(t, t_ref, values)


def _max_error(cosim: RollResult, ref: RollResult, name: str) -> float:
    t = np.asarray(cosim.series["t"])
    return float(np.max(np.abs(np.asarray(cosim.series[name], dtype=float) - _on(ref, name, t))))


def _ratio(error: float, scale: float, natural: float) -> float | None:
    return None if at_roundoff(scale, natural) else error / abs(scale)


def wrench_error(cosim: RollResult, ref: RollResult) -> np.ndarray:
    """max(|F_x - F_x,ref|, |F_y - F_y,ref|, |tau - tau_ref| / R) [N] at each time of ``cosim`` (the reference
    interpolated onto them)."""
    t = np.asarray(cosim.series["t"])
    errors = [np.abs(np.asarray(cosim.series[name], dtype=float) - _on(ref, name, t)) / scale
              for name, scale in (("F_x", 1.0), ("F_y", 1.0), ("tau", ref.config.disc.radius))]
    return np.maximum.reduce(errors)


def _contact_wrench_errors(cosim: RollResult, ref: RollResult) -> dict:
    """contact_wrench_rel and _abs: the largest :func:`wrench_error` over the run [N], and that over the weight
    m g; contact_wrench_mean_rel and _abs: its time mean over the run (trapezoidal) [N], and that over m g."""
    disc = ref.config.disc
    t, error = np.asarray(cosim.series["t"], float), wrench_error(cosim, ref)
    span = t[-1] - t[0]
    mean = float(np.sum(0.5 * (error[1:] + error[:-1]) * np.diff(t)) / span) if span > 0 else float(error[0])
    natural = natural_scales(ref.config)["contact_force"]
    out = {}
    for key, value in (("contact_wrench", float(np.max(error))), ("contact_wrench_mean", mean)):
        out[f"{key}_rel"], out[f"{key}_abs"] = _ratio(value, disc.weight, natural), value
    return out


def nodal_force_errors(cosim: RollResult, ref: RollResult) -> list[dict]:
    """The nodal contact forces of ``cosim`` against ``ref`` at each snapshot time both runs have, in time order.

    One dict per time: ``t`` [s]; ``scale_N``, the largest nodal normal force of the reference max_i Fn_ref,i;
    ``normal_abs`` = max_i |Fn_i - Fn_ref,i| and ``tangential_abs`` = max_i |Ft_i - Ft_ref,i| [N], with
    ``normal_node`` and ``tangential_node`` the (0-based) top node where each is largest; ``normal_rel`` and
    ``tangential_rel``, the two over ``scale_N`` (None where the reference carries no load there: its
    scale at round-off). Snapshots of one run at times the other lacks are left out.
    """
    natural = natural_scales(ref.config)["contact_force"]
    reference = by_time(ref.snapshots)
    rows = []
    for snap in sorted(cosim.snapshots, key=lambda s: s.t_ns):
        other = reference.get(snap.t_ns)
        if other is None:
            continue
        row = {"t": snap.t, "scale_N": float(np.max(other.Fn, initial=0.0))}
        for name, a, b in (("normal", snap.Fn, other.Fn), ("tangential", snap.Ft, other.Ft)):
            a, b = np.asarray(a, float), np.asarray(b, float)
            if a.shape != b.shape:
                raise ValueError(f"snapshot at t = {snap.t} s: {a.size} top nodes against {b.size} in the reference")
            diff = np.abs(a - b)
            node = int(np.argmax(diff)) if diff.size else -1
            row[f"{name}_abs"], row[f"{name}_node"] = (float(diff[node]) if diff.size else 0.0), node
            row[f"{name}_rel"] = _ratio(row[f"{name}_abs"], row["scale_N"], natural)
        rows.append(row)
    return rows


def _nodal_measure(rows: list[dict], name: str) -> tuple[float | None, float]:
    """(largest ``name``_rel over the rows where it is defined, or None; largest ``name``_abs [N]); (NaN,
    NaN) without rows (no common snapshot)."""
    if not rows:
        return float("nan"), float("nan")
    ratios = [r[f"{name}_rel"] for r in rows if r[f"{name}_rel"] is not None]
    return (max(ratios) if ratios else None), max(r[f"{name}_abs"] for r in rows)


def compare(cosim: RollResult, ref: RollResult, absolute: bool = False) -> dict:
    """Relative errors [-] of ``cosim`` against the reference ``ref`` of the same configuration.

    Returns
    -------
    dict with exactly ERROR_KEYS (and ABSOLUTE_KEYS after them if ``absolute``):
    x_rel — max |x - x_ref| / |X_T| (X_T = travel; relative to the mean |x_ref| when X_T = 0);
    sinkage_rel — max |s - s_ref| / mean(s_ref);
    theta_rel, Lz_rel, px_rel — max |e - e_ref| / max |e_ref| of theta, L_z, p_x;
    contact_wrench_rel — the resultant contact wrench on the disc over the whole run: max over the times of
    max(|F_x - F_x,ref|, |F_y - F_y,ref|, |tau - tau_ref| / R) (:func:`wrench_error`), over the weight m g. It
    is set by the contact events: F_y jumps by about 1 % of m g where a node enters contact, faster than any
    step resolves, so an entry one step early or late is an error of that size (see the README);
    contact_wrench_mean_rel — the time mean of the same error over the run, over m g: an entry one step off
    counts its jump times the step, so this one shows the order of the coupling;
    normal_force_rel, tangential_force_rel — the nodal distributions at the common snapshot times (Fig. 7):
    max over the times of max_i |Fn_i - Fn_ref,i| (resp. |Ft_i - Ft_ref,i|) over the largest nodal normal
    force of the reference at that time, max_i Fn_ref,i (over the times where it is not at round-off; NaN
    without common snapshots; :func:`nodal_force_errors` has them time by time).
    A relative error whose scale is at round-off (:func:`at_roundoff`) is None: use the absolute one.
    x_abs, sinkage_abs [m], theta_abs [rad], Lz_abs [kg m²/s], px_abs [kg m/s] — the numerators;
    contact_wrench_abs, contact_wrench_mean_abs [N] — the largest and the mean of max(|dF_x|, |dF_y|,
    |d tau| / R) over the run; normal_force_abs, tangential_force_abs [N] — the largest nodal difference over
    every common snapshot time.
    """
    natural = natural_scales(ref.config)
    travel = abs(ref.config.travel)
    x_scale = travel if travel > 0 else float(np.mean(np.abs(ref.series["x"])))
    scales = {"x": x_scale, "sinkage": float(np.mean(ref.series["sinkage"]))}
    scales.update({name: float(np.max(np.abs(ref.series[name]))) for name in ("theta", "L_z", "p_x")})
    rel, abs_ = {}, {}
    for key, (name, scale) in zip(ERROR_KEYS, scales.items()):
        abs_[key.replace("_rel", "_abs")] = error = _max_error(cosim, ref, name)
        rel[key] = _ratio(error, scale, natural[name])
    for key, value in _contact_wrench_errors(cosim, ref).items():
        (rel if key.endswith("_rel") else abs_)[key] = value
    rows = nodal_force_errors(cosim, ref)
    for name in ("normal", "tangential"):
        rel[f"{name}_force_rel"], abs_[f"{name}_force_abs"] = _nodal_measure(rows, name)
    return {**rel, **abs_} if absolute else rel


def format_error(errors: dict, key: str, digits: int = 3) -> str:
    """Relative error ``key`` of ``errors`` (from ``compare(..., absolute=True)``) as text: "0.123 %", or
    where it is None the absolute error with its unit, "(reference at rest: absolute)", or "n/a" if NaN."""
    value = errors.get(key)
    if value is None:
        abs_key = key.replace("_rel", "_abs")
        return f"{errors[abs_key]:.3g} {ABSOLUTE_UNITS[abs_key]} ({AT_REST})"
    return f"{value * 100:.{digits}f} %" if math.isfinite(value) else "n/a" if math.isnan(value) else "inf %"
