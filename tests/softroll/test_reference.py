"""The monolithic reference of Case 1 and Case 2: rolling kinematics, friction limits, tracking, equilibrium,
settling against the static solver, step convergence and the energy account."""
from dataclasses import replace

import numpy as np
import pytest

from softroll.run_reference import run_reference
from softroll.scenarios import RollConfig, SettleConfig
from softroll.settle import run_settle

BASE = RollConfig(snapshot_times=())          # Case 2, 2 s: the tests that run it all are marked slow


@pytest.fixture(scope="module")
def roll():
    return run_reference(BASE)


@pytest.fixture(scope="module")
def roll_half_step():
    return run_reference(replace(BASE, step=BASE.step / 2))


@pytest.mark.slow
def test_rolls_clockwise_without_gross_slip(roll):
    s = roll.series
    moving = s["vx"] > 0.05 * s["vx"].max()
    assert np.all(s["L_z"][moving] < 0)                            # clockwise while moving in +x
    radius = BASE.disc.radius - s["sinkage"]                        # rolling radius of the sunk disc
    slip = np.abs(s["vx"] + s["omega"] * radius)                    # surface speed of the disc's lowest point
    assert slip[moving].max() < 0.02 * s["vx"].max()
    assert s["theta"][-1] == pytest.approx(-BASE.travel / BASE.disc.radius, rel=0.02)


def test_frictionless_disc_slides_without_turning():
    config = replace(BASE, stop_time=0.6, contact=replace(BASE.contact, mu_static=0.0, mu_kinetic=0.0))
    s = run_reference(config).series
    assert s["x"][-1] - BASE.x0 > 0.05 * BASE.travel
    assert np.abs(s["theta"]).max() < 1e-9 and np.abs(s["omega"]).max() < 1e-7


@pytest.mark.slow
def test_tracking_error_stays_bounded(roll):
    s = roll.series
    error = np.abs(s["x_d"] - s["x"])
    assert error.max() < 0.02 * BASE.travel
    assert error[-1] < 1e-6                                         # at rest on target after the move
    assert s["x"][-1] == pytest.approx(BASE.x0 + BASE.travel, abs=1e-6)


def test_no_transient_from_static_equilibrium():
    s = run_reference(replace(BASE, travel=0.0, stop_time=0.3)).series
    for name, scale in (("x", 1e-9), ("y", 1e-9), ("theta", 1e-7), ("vx", 1e-7), ("vy", 1e-7)):
        assert np.abs(s[name] - s[name][0]).max() < scale, name
    assert np.abs(s["F_y"] - BASE.disc.weight).max() < 1e-6 * BASE.disc.weight


@pytest.mark.slow                       # 1 s settle runs, 1000 monolithic steps each
@pytest.mark.parametrize("weight", [9.81, 98.1])
def test_settling_matches_static_solver(weight):
    result = run_settle(SettleConfig(weight=weight, duration=1.0))
    assert abs(result.rel_diff) < 0.01
    s = result.series
    assert s["max_deformation"].max() > 1.2 * s["max_deformation"][-1]     # it did fall and overshoot


@pytest.mark.slow
def test_halving_the_step_changes_little(roll, roll_half_step):
    a, b = roll.series, roll_half_step.series
    t = a["t"]
    diff = {name: np.abs(a[name] - np.interp(t, b["t"], b[name])).max() for name in ("x", "sinkage", "L_z")}
    assert diff["x"] < 1e-3 * BASE.travel
    assert diff["sinkage"] < 1e-3 * a["sinkage"].mean()
    assert diff["L_z"] < 1e-3 * np.abs(a["L_z"]).max()


@pytest.mark.slow
def test_energy_account_closes(roll, roll_half_step):
    for run in (roll, roll_half_step):
        e = run.energy
        assert e.dissipated_by["material_J"] > 0 and e.dissipated_by["friction_J"] >= 0
        assert abs(e.residual_rel) <= 0.01
    # the residual is integration error: it shrinks with the step
    assert abs(roll_half_step.energy.residual_J) < abs(roll.energy.residual_J)


def test_invalid_roll_configuration_is_refused():
    with pytest.raises(ValueError, match="x0 \\+ travel must be > 0 and < 0.25 m"):
        RollConfig(travel=0.3)
    with pytest.raises(ValueError, match="kp must be"):
        RollConfig(kp=-1.0)
