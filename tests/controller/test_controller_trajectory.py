"""Tests of the 7th-order rest-to-rest trajectory against independent results."""

import math

import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from softroll.controller import RestToRestTrajectory
from softroll.scenarios import RollConfig

#: the Case 2 move (the trajectory itself has no scenario defaults)
CASE2 = RollConfig().trajectory()
CASES = [
    CASE2,
    RestToRestTrajectory(start=0.1, travel=0.3, duration=2.0, t_start=0.5),
    RestToRestTrajectory(start=-0.2, travel=-0.15, duration=0.4, t_start=-1.0),
]


def textbook_s() -> np.ndarray:
    """s(tau) from s'(tau) = c tau^3 (1 - tau)^3 (triple roots: v = a = j = 0 at both ends)."""
    ds = P.polymul(P.polypow([0.0, 1.0], 3), P.polypow([1.0, -1.0], 3))
    s = P.polyint(ds)  # s(0) = 0
    return s / P.polyval(1.0, s)  # s(1) = 1


def solve_bound() -> float:
    """The round-off bound of the unit coefficients (dimensionless): ``numpy.linalg.solve`` of the 8x8
    end-condition system is backward stable, so its error is at most cond(A) eps |c| (normwise, 2-norm)."""
    rows = [[math.perm(k, j) * tau ** (k - j) if k >= j else 0.0 for k in range(8)]
            for tau in (0.0, 1.0) for j in range(4)]
    return np.linalg.cond(rows) * np.finfo(float).eps * np.linalg.norm(textbook_s())


@pytest.fixture
def round_off(trajectory_round_off):
    """``round_off(traj, order=0)``: conftest's trajectory_round_off for the move ``traj`` [m/s^order]."""
    return lambda traj, order=0: trajectory_round_off(traj.travel, traj.duration, order, traj.start)


def tau_of(traj: RestToRestTrajectory, t):
    return (np.asarray(t) - traj.t_start) / traj.duration


def test_textbook_closed_form_is_35_84_70_20():
    # the normalisation by s(1) = sum of the integrated terms, which cancel: its relative error is at most
    # 8 eps times the terms' magnitudes over their sum
    s = P.polyint(P.polymul(P.polypow([0.0, 1.0], 3), P.polypow([1.0, -1.0], 3)))
    cancellation = np.abs(s).sum() / abs(s.sum())
    np.testing.assert_allclose(textbook_s(), [0, 0, 0, 0, 35, -84, 70, -20], rtol=8 * np.finfo(float).eps * cancellation)


@pytest.mark.parametrize("traj", CASES)
def test_agrees_with_closed_form(traj, round_off):
    t = traj.t_start + traj.duration * np.linspace(0.0, 1.0, 101)
    tau = tau_of(traj, t)
    expected = traj.start + traj.travel * (35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7)
    np.testing.assert_allclose(traj.position(t), expected, rtol=0, atol=round_off(traj))


@pytest.mark.parametrize("traj", CASES)
def test_coefficients_scale_to_physical_time(traj):
    c = textbook_s()
    expected = traj.travel * c / traj.duration ** np.arange(8)
    expected[0] += traj.start
    # the unit coefficients' bound, scaled to physical time like the coefficients (the start adds one ulp)
    tolerance = solve_bound() * abs(traj.travel) / traj.duration ** np.arange(8)
    tolerance[0] += np.spacing(abs(traj.start))
    np.testing.assert_array_less(np.abs(traj.coefficients - expected), tolerance)
    # eq. (13) in local time reproduces position()
    t = traj.t_start + traj.duration * np.array([0.1, 0.37, 0.8])
    np.testing.assert_allclose(
        P.polyval(t - traj.t_start, traj.coefficients), traj.position(t), atol=1e-12
    )


@pytest.mark.parametrize("traj", CASES)
def test_end_conditions(traj, round_off):
    t0, t1 = traj.t_start, traj.t_start + traj.duration
    assert traj.position(t0) == pytest.approx(traj.start, abs=round_off(traj))
    assert traj.position(t1) == pytest.approx(traj.start + traj.travel, abs=round_off(traj))
    for order, f in enumerate((traj.velocity, traj.acceleration, traj.jerk), start=1):
        assert f(t0) == pytest.approx(0.0, abs=round_off(traj, order))
        assert f(t1) == pytest.approx(0.0, abs=round_off(traj, order))


@pytest.mark.parametrize("traj", CASES)
def test_continuity_at_both_ends(traj):
    # x, v, a and jerk are all continuous (C3); a jump would be O(travel / duration^order)
    h = 1e-9 * traj.duration
    for t_end in (traj.t_start, traj.t_start + traj.duration):
        funcs = (traj.position, traj.velocity, traj.acceleration, traj.jerk)
        for order, f in enumerate(funcs):
            tol = 1e-5 * abs(traj.travel) / traj.duration**order
            assert f(t_end - h) == pytest.approx(f(t_end + h), abs=tol)


@pytest.mark.parametrize("traj", CASES)
def test_constant_outside_the_move(traj):
    t_before = traj.t_start - np.array([10.0, 1.0, 1e-3])
    t_after = traj.t_start + traj.duration + np.array([1e-3, 1.0, 10.0])
    np.testing.assert_array_equal(traj.position(t_before), traj.start)
    np.testing.assert_array_equal(traj.position(t_after), traj.start + traj.travel)
    for f in (traj.velocity, traj.acceleration, traj.jerk):
        np.testing.assert_array_equal(f(np.concatenate([t_before, t_after])), 0.0)


@pytest.mark.parametrize("traj", CASES)
def test_monotonic_in_direction_of_travel(traj):
    t = traj.t_start + traj.duration * np.linspace(-0.1, 1.1, 2001)
    direction = math.copysign(1.0, traj.travel)
    assert np.all(direction * np.diff(traj.position(t)) >= -1e-15)
    assert np.all(direction * traj.velocity(t) >= -1e-12)


@pytest.mark.parametrize("traj", CASES)
def test_symmetry_about_midpoint(traj, round_off):
    t_mid = traj.t_start + 0.5 * traj.duration
    assert traj.position(t_mid) == pytest.approx(traj.start + 0.5 * traj.travel, abs=round_off(traj))
    d = traj.duration * np.linspace(0.0, 0.5, 21)
    np.testing.assert_allclose(
        traj.position(t_mid + d) + traj.position(t_mid - d),
        2 * traj.start + traj.travel,
        atol=2 * round_off(traj),
    )
    # peak velocity s'(1/2) = 140 / 64 (from s' = 140 tau^3 (1 - tau)^3)
    assert traj.velocity(t_mid) == pytest.approx(140 / 64 * traj.travel / traj.duration, abs=round_off(traj, 1))


@pytest.mark.parametrize("traj", CASES)
def test_derivatives_match_finite_differences(traj):
    h = 1e-6 * traj.duration
    t = traj.t_start + traj.duration * np.linspace(0.05, 0.95, 19)
    pairs = [
        (traj.position, traj.velocity),
        (traj.velocity, traj.acceleration),
        (traj.acceleration, traj.jerk),
    ]
    for order, (f, df) in enumerate(pairs, start=1):
        scale = abs(traj.travel) / traj.duration**order
        fd = (f(t + h) - f(t - h)) / (2 * h)
        np.testing.assert_allclose(fd, df(t), rtol=0, atol=1e-6 * scale)


def test_scalar_returns_float_and_array_returns_array():
    traj = CASE2
    for f in (traj.position, traj.velocity, traj.acceleration, traj.jerk):
        assert type(f(0.3)) is float
        assert type(f(np.float64(0.3))) is float
        out = f([0.1, 0.2, 0.3])
        assert isinstance(out, np.ndarray) and out.shape == (3,)
        assert f(np.zeros((2, 2))).shape == (2, 2)


def test_coefficients_is_a_copy():
    traj = CASE2
    traj.coefficients[:] = 0.0
    assert traj.position(0.5) == pytest.approx(traj.start + traj.travel / 2)


ARGS = {"start": CASE2.start, "travel": CASE2.travel, "duration": CASE2.duration}


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"duration": 0.0}, "duration"),
        ({"duration": -1.0}, "duration"),
        ({"duration": math.inf}, "duration"),
        ({"duration": math.nan}, "duration"),
        ({"start": math.nan}, "start"),
        ({"travel": math.inf}, "travel"),
        ({"t_start": -math.inf}, "t_start"),
        ({"travel": "far"}, "travel"),
    ],
)
def test_invalid_parameters_raise(kwargs, name):
    with pytest.raises(ValueError, match=name):
        RestToRestTrajectory(**{**ARGS, **kwargs})


def test_duration_message_names_range():
    with pytest.raises(ValueError, match=r"duration must be .*> 0 s"):
        RestToRestTrajectory(**{**ARGS, "duration": -2.0})


def test_start_travel_and_duration_are_required():
    with pytest.raises(TypeError):
        RestToRestTrajectory()  # no scenario default in the component: the move comes from the scenario
    assert RestToRestTrajectory(0.075, 0.1, 1.0) == CASE2 and CASE2.t_start == 0.0
