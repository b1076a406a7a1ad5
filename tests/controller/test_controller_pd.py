"""Tests of the PD law (eqs. (15)-(17)) and the trajectory controller."""

import math

import numpy as np
import pytest

from softroll.controller import (
    ControllerOutput,
    PDGains,
    RestToRestTrajectory,
    TrajectoryController,
    pd_force,
)
from softroll.scenarios import RollConfig

CASE2 = RollConfig()
#: the Case 2 trajectory and gains (the components themselves have no scenario defaults)
TRAJECTORY, GAINS = CASE2.trajectory(), PDGains(kp=CASE2.kp, kd=CASE2.kd)


def test_pd_force_hand_computation():
    # error = 0.10 - 0.09 = 0.01 m ; rate = 0.2 - 0.25 = -0.05 m/s
    # F = 5000 * 0.01 + 300 * (-0.05) = 50 - 15 = 35 N
    out = pd_force(PDGains(kp=5000.0, kd=300.0), x_d=0.10, v_d=0.2, x=0.09, v=0.25)
    assert isinstance(out, ControllerOutput)
    assert out.force == pytest.approx(35.0, rel=1e-12)
    assert out.error == pytest.approx(0.01, rel=1e-12)
    assert out.error_rate == pytest.approx(-0.05, rel=1e-12)
    assert (out.x_d, out.v_d) == (0.10, 0.2)


def test_gains_are_required_and_case2_sets_them():
    with pytest.raises(TypeError):
        PDGains()  # no scenario default in the component: the gains come from the scenario
    assert (CASE2.kp, CASE2.kd) == (5000.0, 300.0)
    assert CASE2.controller().gains == PDGains(kp=5000.0, kd=300.0)


def test_sign_conventions():
    gains = PDGains(kp=100.0, kd=10.0)
    assert pd_force(gains, 1.0, 0.0, 0.5, 0.0).force > 0  # behind target -> push forward (+x)
    assert pd_force(gains, 0.5, 0.0, 1.0, 0.0).force < 0  # ahead of target -> pull back
    assert pd_force(gains, 0.0, 0.0, 0.0, 2.0).force < 0  # too fast -> brake
    assert pd_force(gains, 0.0, 2.0, 0.0, 0.0).force > 0  # too slow -> accelerate
    assert pd_force(gains, 0.3, -0.2, 0.3, -0.2).force == 0.0  # on track -> no force


def test_zero_gains_give_zero_force():
    assert pd_force(PDGains(kp=0.0, kd=0.0), 1.0, 1.0, 0.0, 0.0).force == 0.0


def test_controller_tracks_trajectory(trajectory_round_off):
    traj = RestToRestTrajectory(start=0.075, travel=0.1, duration=1.0, t_start=0.2)
    gains = PDGains(kp=2000.0, kd=50.0)
    ctrl = TrajectoryController(traj, gains)
    t, x, v = 0.6, 0.09, 0.05
    out = ctrl(t, x, v)
    tau = (t - traj.t_start) / traj.duration
    x_d = 0.075 + 0.1 * (35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7)
    v_d = 0.1 * (140 * tau**3 - 420 * tau**4 + 420 * tau**5 - 140 * tau**6)
    # x_d and v_d come from the coefficients of an 8x8 LAPACK solve: the round-off of its componentwise condition
    dx, dv = trajectory_round_off(0.1, 1.0, start=0.075), trajectory_round_off(0.1, 1.0, order=1)
    assert out.x_d == pytest.approx(x_d, abs=dx)
    assert out.v_d == pytest.approx(v_d, abs=dv)
    assert out.force == pytest.approx(2000.0 * (x_d - x) + 50.0 * (v_d - v), abs=2000.0 * dx + 50.0 * dv)


def test_controller_at_rest_before_and_after_move():
    traj = TRAJECTORY
    ctrl = TrajectoryController(traj, GAINS)
    assert ctrl(-1.0, traj.start, 0.0).force == 0.0
    assert ctrl(5.0, traj.start + traj.travel, 0.0).force == pytest.approx(0.0, abs=1e-10)


def test_force_derivatives_by_finite_differences():
    ctrl = TrajectoryController(TRAJECTORY, PDGains(kp=1234.0, kd=56.0))
    dfdx, dfdv = ctrl.force_derivatives()
    assert (dfdx, dfdv) == (-1234.0, -56.0)
    t, x, v, h = 0.4, 0.1, 0.02, 1e-4
    fd_x = (ctrl(t, x + h, v).force - ctrl(t, x - h, v).force) / (2 * h)
    fd_v = (ctrl(t, x, v + h).force - ctrl(t, x, v - h).force) / (2 * h)
    assert fd_x == pytest.approx(dfdx, rel=1e-8)
    assert fd_v == pytest.approx(dfdv, rel=1e-8)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"kp": -1.0}, "kp"),
        ({"kd": -0.1}, "kd"),
        ({"kp": math.nan}, "kp"),
        ({"kd": math.inf}, "kd"),
    ],
)
def test_invalid_gains_raise(kwargs, name):
    with pytest.raises(ValueError, match=rf"{name} must be .*>= 0"):
        PDGains(**{"kp": CASE2.kp, "kd": CASE2.kd, **kwargs})


def test_non_finite_signals_raise():
    with pytest.raises(ValueError, match="x must be"):
        pd_force(GAINS, 0.0, 0.0, np.nan, 0.0)
    with pytest.raises(ValueError, match="t must be"):
        TrajectoryController(TRAJECTORY, GAINS)(np.inf, 0.0, 0.0)


def test_controller_rejects_wrong_types():
    with pytest.raises(TypeError, match="trajectory"):
        TrajectoryController(None, GAINS)
    with pytest.raises(TypeError, match="gains"):
        TrajectoryController(TRAJECTORY, (1.0, 2.0))
