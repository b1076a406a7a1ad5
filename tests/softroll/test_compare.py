"""The error measures of ``softroll.compare`` on hand-made results: a known error gives its known value, no
error gives 0, and each measure says what it measures (the resultant wrench over the run; the normal and the
tangential nodal forces at the snapshot times, each over the largest nodal normal force)."""
from __future__ import annotations

import numpy as np
import pytest

from softroll.compare import ABSOLUTE_KEYS, ERROR_KEYS, FORCE_KEYS, compare, format_error, nodal_force_errors
from softroll.results import RollResult, Snapshot
from softroll.scenarios import RollConfig

CONFIG = RollConfig(travel=0.1, stop_time=1.0)
WEIGHT = CONFIG.disc.weight                     # m g = 49.05 N
RADIUS = CONFIG.disc.radius                     # 0.05 m


def _result(t, fn_ft=(), x=None, y=None, theta=None, L=None, p=None, F_x=None, F_y=None, tau=None) -> RollResult:
    """A RollResult on times ``t`` with the given columns (a smooth default for each) and snapshots
    ``fn_ft``: (t, Fn, Ft) tuples."""
    t = np.asarray(t, float)
    default = {"x": 0.075 + 0.1 * t, "y": 0.055 - 4e-4 + 0 * t, "theta": -2.0 * t, "L_z": 0.5 * t,
               "p_x": 1.0 * t, "F_x": 0.5 * t, "F_y": WEIGHT + 0.2 * t, "tau": -0.01 * t}
    given = {"x": x, "y": y, "theta": theta, "L_z": L, "p_x": p, "F_x": F_x, "F_y": F_y, "tau": tau}
    series = {"t": t, **{k: default[k] if v is None else np.asarray(v, float) for k, v in given.items()}}
    series["sinkage"] = CONFIG.layer.thickness + CONFIG.disc.radius - series["y"]
    zeros = np.zeros(3)
    snaps = [Snapshot(ts, zeros, zeros, zeros, np.asarray(fn, float), np.asarray(ft, float), zeros)
             for ts, fn, ft in fn_ft]
    return RollResult(config=CONFIG, series=series, snapshots=snaps, frames=[], energy=None, wall_s=0.0,
                      steps=len(t))


T_REF = np.linspace(0.0, 1.0, 11)
SNAPS_REF = [(0.0, [3.0, 4.0, 0.0], [0.5, 0.0, -0.5]),        # max Fn 4 N
             (0.5, [1.0, 8.0, 2.0], [0.1, 0.2, 0.3])]         # max Fn 8 N


def test_no_error_gives_zero_for_every_measure():
    ref = _result(T_REF, SNAPS_REF)
    errors = compare(_result(T_REF, SNAPS_REF), ref, absolute=True)
    assert tuple(errors) == ERROR_KEYS + ABSOLUTE_KEYS
    assert set(FORCE_KEYS) <= set(ERROR_KEYS) and "contact_force_rel" not in errors
    assert all(value == 0.0 for value in errors.values()), errors


def test_compare_against_hand_made_series():
    y_ref = 0.055 - 4e-4 + 0 * T_REF                               # sinkage 0.4 mm
    ref = _result(T_REF, [(0.0, [3.0, 4.0, 0.0], [0, 0, 0]), (0.5, [1.0, 0.0, 0.0], [0, 0, 0])], y=y_ref)
    # the co-simulation on a finer, shifted grid: the reference is interpolated onto it (linear data)
    t = np.linspace(0.0, 1.0, 21)
    cosim = _result(t, [(0.0, [3.0, 4.0, 1.0], [0, 0, 0]), (0.5, [1.0, 0.0, 0.0], [0, 0, 0]),
                        (0.7, [9.0, 9.0, 9.0], [0, 0, 0])],
                    x=0.075 + 0.1 * t + 2e-4 * t, y=0.055 - 4.2e-4 + 0 * t, theta=-2.0 * t - 0.01 * t,
                    L=0.5 * t + 0.025 * np.sin(np.pi * t))
    errors = compare(cosim, ref)
    assert tuple(errors) == ERROR_KEYS
    assert errors["x_rel"] == pytest.approx(2e-4 / 0.1)            # max at t = 1: 2e-4 m over X_T
    assert errors["sinkage_rel"] == pytest.approx(2e-5 / 4e-4)     # 0.02 mm over the mean 0.4 mm
    assert errors["theta_rel"] == pytest.approx(0.01 / 2.0)        # 0.01 rad over max |theta_ref| = 2 rad
    assert errors["Lz_rel"] == pytest.approx(0.025 / 0.5)          # sin peak at t = 0.5
    assert errors["px_rel"] == 0.0
    assert errors["contact_wrench_rel"] == pytest.approx(0.0, abs=1e-14)   # the same (linear) wrench on both grids
    assert errors["normal_force_rel"] == pytest.approx(1.0 / 4.0)  # 1 N at node 2 over max Fn_ref = 4 N; t = 0.7 unmatched
    assert errors["tangential_force_rel"] == 0.0


def test_the_wrench_error_is_the_largest_of_F_x_F_y_and_tau_over_R_over_the_weight():
    ref = _result(T_REF, SNAPS_REF)
    t = np.linspace(0.0, 1.0, 41)                                  # a finer grid: the reference interpolated
    bump = np.where(np.isclose(t, 0.25), 1.0, 0.0)                 # between two reference times
    base = _result(t)
    for column, size, expected in (("F_x", 0.3, 0.3), ("F_y", -0.4, 0.4), ("tau", 0.02, 0.02 / RADIUS)):
        columns = {c: base.series[c] + (size * bump if c == column else 0.0) for c in ("F_x", "F_y", "tau")}
        errors = compare(_result(t, SNAPS_REF, **columns), ref, absolute=True)
        assert errors["contact_wrench_abs"] == pytest.approx(expected, rel=1e-9), column
        assert errors["contact_wrench_rel"] == pytest.approx(expected / WEIGHT, rel=1e-9), column
        assert errors["normal_force_rel"] == errors["tangential_force_rel"] == 0.0
        # its time mean: one sample off by e on a grid of 0.025 s is e * 0.025 s over the 1 s run (trapezoids)
        assert errors["contact_wrench_mean_abs"] == pytest.approx(expected * 0.025, rel=1e-9), column
        assert errors["contact_wrench_mean_rel"] == pytest.approx(expected * 0.025 / WEIGHT, rel=1e-9), column
    # all three at once: the largest counts (tau / R = 0.6 N), not their sum nor their norm
    both = _result(t, SNAPS_REF, F_x=base.series["F_x"] + 0.3 * bump, F_y=base.series["F_y"] + 0.4 * bump,
                   tau=base.series["tau"] + 0.03 * bump)
    assert compare(both, ref)["contact_wrench_rel"] == pytest.approx(0.6 / WEIGHT)
    # an offset of 1 % of the weight all along: 1 % for the largest and for the mean
    offset = compare(_result(t, SNAPS_REF, F_y=base.series["F_y"] + 0.01 * WEIGHT), ref)
    assert offset["contact_wrench_rel"] == pytest.approx(0.01) and offset["contact_wrench_mean_rel"] == pytest.approx(0.01)


def test_nodal_measures_take_the_largest_node_over_the_largest_normal_force_at_each_time():
    ref = _result(T_REF, SNAPS_REF)
    # t = 0: Fn off by 0.2 N at node 1, Ft by 0.4 N at node 2 (max Fn_ref 4 N);
    # t = 0.5: Fn off by 0.4 N at node 0, Ft by 0.6 N at node 1 (max Fn_ref 8 N)
    cosim = _result(T_REF, [(0.0, [3.0, 4.2, 0.0], [0.5, 0.0, -0.1]),
                            (0.5, [1.4, 8.0, 2.0], [0.1, 0.8, 0.3])])
    errors = compare(cosim, ref, absolute=True)
    # the largest ratio over the times (0.2 / 4 > 0.4 / 8; 0.4 / 4 > 0.6 / 8), the largest absolute one
    assert errors["normal_force_rel"] == pytest.approx(0.2 / 4.0)
    assert errors["tangential_force_rel"] == pytest.approx(0.4 / 4.0)
    assert errors["normal_force_abs"] == pytest.approx(0.4) and errors["tangential_force_abs"] == pytest.approx(0.6)
    rows = nodal_force_errors(cosim, ref)
    assert [r["t"] for r in rows] == [0.0, 0.5] and [r["scale_N"] for r in rows] == [4.0, 8.0]
    assert [(r["normal_node"], r["tangential_node"]) for r in rows] == [(1, 2), (0, 1)]
    assert rows[1]["normal_rel"] == pytest.approx(0.05) and rows[1]["tangential_rel"] == pytest.approx(0.075)
    # the tangential measure is over the normal force, so a tangential force near zero does not blow it up
    assert errors["tangential_force_rel"] < 1.0


def test_nodal_measures_skip_an_unloaded_reference_and_need_common_snapshots():
    unloaded = [(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]), (0.5, [1.0, 8.0, 2.0], [0.1, 0.2, 0.3])]
    ref = _result(T_REF, unloaded)
    cosim = _result(T_REF, [(0.0, [0.0, 0.3, 0.0], [0.0, 0.0, 0.0]), (0.5, [1.0, 8.0, 2.8], [0.1, 0.2, 0.3])])
    errors = compare(cosim, ref, absolute=True)
    assert nodal_force_errors(cosim, ref)[0]["normal_rel"] is None     # no load at t = 0: no scale
    assert errors["normal_force_rel"] == pytest.approx(0.8 / 8.0)     # the ratio where there is a load ...
    assert errors["normal_force_abs"] == pytest.approx(0.8)           # ... the absolute one everywhere
    only_unloaded = _result(T_REF, unloaded[:1])
    assert compare(_result(T_REF, [(0.0, [0.0, 0.3, 0.0], [0.0, 0.0, 0.0])]), only_unloaded, absolute=True)[
        "normal_force_rel"] is None
    none_common = compare(_result(T_REF, [(0.7, [1.0, 1.0, 1.0], [0.0, 0.0, 0.0])]), ref, absolute=True)
    assert all(np.isnan(none_common[k]) for k in ("normal_force_rel", "tangential_force_rel", "normal_force_abs"))
    assert none_common["contact_wrench_rel"] == 0.0                   # the wrench is a time series: still there


def test_nodal_measures_refuse_snapshots_of_another_mesh():
    ref = _result(T_REF, SNAPS_REF)
    with pytest.raises(ValueError, match="2 top nodes against 3"):
        compare(_result(T_REF, [(0.5, [1.0, 8.0], [0.0, 0.0])]), ref)


def test_format_error_of_the_force_measures():
    errors = {"contact_wrench_rel": 0.0075, "contact_wrench_abs": 0.37, "normal_force_rel": None,
              "normal_force_abs": 0.4, "tangential_force_rel": float("nan"), "tangential_force_abs": float("nan")}
    assert format_error(errors, "contact_wrench_rel") == "0.750 %"
    assert format_error(errors, "normal_force_rel") == "0.4 N (reference at rest: absolute)"
    assert format_error(errors, "tangential_force_rel") == "n/a"
