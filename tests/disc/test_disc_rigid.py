"""Tests of the rigid disc against closed forms and independent integrals."""

import math

import numpy as np
import pytest

from softroll.disc import STANDARD_GRAVITY, DiscParameters, DiscState, kinetic_energy, momenta, rim_velocity, step
from softroll.scenarios import RollConfig

PARAMS = DiscParameters(mass=2.0, radius=0.1, gravity=9.81)
EPS = np.finfo(float).eps


def sum_rel(terms) -> float:
    """Relative round-off bound of ``sum(terms)`` over the disc quadrature: recursive summation errs by at most
    (n - 1) u sum|t| (u = eps / 2), each term by a few ulps of its factors (the Gauss nodes, from an eigensolve,
    one Newton step polished): 2 n eps sum|t| / |sum t| covers both."""
    terms = np.asarray(terms)
    return 2 * terms.size * EPS * np.abs(terms).sum() / abs(terms.sum())


def disc_quadrature(radius: float, mass: float):
    """Points and masses exactly integrating polynomials of degree <= 5 in r over a uniform disc."""
    xi, w = np.polynomial.legendre.leggauss(3)
    r = 0.5 * radius * (xi + 1.0)
    w_r = 0.5 * radius * w * r  # area element r dr
    phi = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    rr, pp = np.meshgrid(r, phi, indexing="ij")
    area_w = np.outer(w_r, np.full(phi.size, 2 * np.pi / phi.size))
    points = np.column_stack((rr.ravel() * np.cos(pp.ravel()), rr.ravel() * np.sin(pp.ravel())))
    return points, mass * area_w.ravel() / (np.pi * radius**2)


def test_parameters_defaults_inertia_weight():
    with pytest.raises(TypeError):
        DiscParameters()  # no scenario default in the component: mass and radius come from the scenario
    assert DiscParameters(mass=5.0, radius=0.05).gravity == STANDARD_GRAVITY == 9.81
    p = RollConfig().disc  # Case 2
    assert (p.mass, p.radius, p.gravity) == (5.0, 0.05, 9.81)
    assert p.inertia == pytest.approx(5.0 * 0.05**2 / 2, rel=1e-15)
    assert p.weight == pytest.approx(49.05, rel=1e-15)


def test_inertia_equals_integral_of_r_squared():
    points, dm = disc_quadrature(PARAMS.radius, PARAMS.mass)
    assert np.sum(dm) == pytest.approx(PARAMS.mass, rel=sum_rel(dm))
    r2_dm = dm * np.sum(points**2, axis=1)
    assert np.sum(r2_dm) == pytest.approx(PARAMS.inertia, rel=sum_rel(r2_dm))


def test_rim_velocity_matches_cross_product():
    rng = np.random.default_rng(1)
    twist = np.array([0.3, -0.2, 4.0])
    r = rng.normal(size=(7, 2))
    r3 = np.column_stack((r, np.zeros(7)))
    w3 = np.array([0.0, 0.0, twist[2]])
    expected = np.array([twist[0], twist[1], 0.0]) - np.cross(r3, w3)  # eq. (1)
    out = rim_velocity(twist, r)
    assert out.shape == (7, 2)
    np.testing.assert_allclose(out, expected[:, :2], rtol=0, atol=1e-14)
    np.testing.assert_allclose(expected[:, 2], 0.0)


def test_rim_velocity_single_point_and_rolling():
    # rolling without slip to the right: omega = -v / R, contact point (0, -R) is at rest
    v, R = 0.5, 0.1
    twist = (v, 0.0, -v / R)
    np.testing.assert_allclose(rim_velocity(twist, (0.0, -R)), [[0.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(rim_velocity(twist, (0.0, R)), [[2 * v, 0.0]], atol=1e-15)


def test_momenta_and_energy_match_disc_integrals():
    twist = np.array([0.7, -0.4, 12.0])
    points, dm = disc_quadrature(PARAMS.radius, PARAMS.mass)
    v_p = rim_velocity(twist, points)
    p_x, p_y, l_z = momenta(PARAMS, twist)
    for value, terms in [(p_x, dm * v_p[:, 0]), (p_y, dm * v_p[:, 1]),
                         (l_z, dm * (points[:, 0] * v_p[:, 1] - points[:, 1] * v_p[:, 0])),
                         (kinetic_energy(PARAMS, twist), 0.5 * dm * np.sum(v_p**2, axis=1))]:
        assert value == pytest.approx(np.sum(terms), rel=sum_rel(terms))


def test_momenta_hand_values():
    # m = 2 kg, I = 2 * 0.01 / 2 = 0.01 kg m2
    assert momenta(PARAMS, (1.0, -3.0, 5.0)) == pytest.approx((2.0, -6.0, 0.05), rel=1e-14)
    assert kinetic_energy(PARAMS, (1.0, -3.0, 5.0)) == pytest.approx(
        0.5 * 2.0 * 10.0 + 0.5 * 0.01 * 25.0, rel=1e-14
    )


def closed_form(state, accel, t):
    return (
        state.pose + state.twist * t + 0.5 * accel * t**2,
        state.twist + accel * t,
    )


def test_step_exact_for_constant_efforts():
    state0 = DiscState(pose=[0.1, 0.02, 0.3], twist=[0.5, -0.1, 2.0])
    wrench, f_c = np.array([1.5, 30.0, -0.02]), 4.0
    accel = np.array(
        [(wrench[0] + f_c) / PARAMS.mass, wrench[1] / PARAMS.mass - PARAMS.gravity,
         wrench[2] / PARAMS.inertia]
    )
    dt, n = 1e-3, 250
    # each step rounds pose and twist a few times (the pose also takes the twist's error): 4 N eps |x| after N steps,
    # |x| at its largest over the run (at one end: the motion is quadratic)
    scale = np.abs(np.concatenate([state0.pose, state0.twist, *closed_form(state0, accel, n * dt)])).max()
    state = state0
    for k in range(1, n + 1):
        state = step(PARAMS, state, wrench, f_c, dt)
        if k % 50 == 0:
            pose, twist = closed_form(state0, accel, k * dt)
            np.testing.assert_allclose(state.pose, pose, rtol=0, atol=4 * k * EPS * scale)
            np.testing.assert_allclose(state.twist, twist, rtol=0, atol=4 * k * EPS * scale)
    big = step(PARAMS, state0, wrench, f_c, n * dt)
    np.testing.assert_allclose(state.pose, big.pose, rtol=0, atol=4 * n * EPS * scale)
    np.testing.assert_allclose(state.twist, big.twist, rtol=0, atol=4 * n * EPS * scale)


def test_step_energy_balance():
    # constant efforts: change in kinetic energy equals work of all efforts (incl. weight)
    state0 = DiscState(pose=[0.0, 0.0, 0.0], twist=[0.2, 0.1, -1.0])
    wrench, f_c = np.array([-2.0, 25.0, 0.05]), 3.0
    state1 = step(PARAMS, state0, wrench, f_c, 0.04)
    d = state1.pose - state0.pose
    work = (wrench[0] + f_c) * d[0] + (wrench[1] - PARAMS.weight) * d[1] + wrench[2] * d[2]
    d_ke = kinetic_energy(PARAMS, state1.twist) - kinetic_energy(PARAMS, state0.twist)
    assert d_ke == pytest.approx(work, rel=1e-12)


def test_free_fall():
    state = DiscState(pose=[0.0, 1.0, 0.0], twist=[0.0, 0.0, 0.0])
    for _ in range(100):
        state = step(PARAMS, state, (0.0, 0.0, 0.0), 0.0, 0.005)
    t = 0.5
    np.testing.assert_allclose(state.pose, [0.0, 1.0 - 0.5 * 9.81 * t**2, 0.0], atol=1e-12)
    np.testing.assert_allclose(state.twist, [0.0, -9.81 * t, 0.0], atol=1e-12)


def test_weight_balanced_by_contact_force_stays_at_rest():
    state = DiscState(pose=[0.0, 0.05, 0.0])
    out = step(PARAMS, state, (0.0, PARAMS.weight, 0.0), 0.0, 0.1)
    np.testing.assert_allclose(out.pose, state.pose, atol=1e-15)
    np.testing.assert_allclose(out.twist, 0.0, atol=1e-15)


def test_positive_torque_spins_counter_clockwise():
    state = step(PARAMS, DiscState(), (0.0, PARAMS.weight, 0.01), 0.0, 0.1)
    assert state.twist[2] == pytest.approx(0.01 / PARAMS.inertia * 0.1, rel=1e-14)
    assert state.pose[2] > 0.0
    # a CCW spin moves the top of the disc towards -x
    assert rim_velocity(state.twist, (0.0, PARAMS.radius))[0, 0] < 0.0


def test_actuator_pushes_along_plus_x():
    state = step(PARAMS, DiscState(), (0.0, PARAMS.weight, 0.0), 8.0, 0.1)
    assert state.twist[0] == pytest.approx(8.0 / PARAMS.mass * 0.1, rel=1e-14)
    assert state.twist[1] == 0.0 and state.twist[2] == 0.0


def test_step_does_not_modify_input_and_zero_dt():
    state = DiscState(pose=[1.0, 2.0, 3.0], twist=[4.0, 5.0, 6.0])
    out = step(PARAMS, state, (1.0, 1.0, 1.0), 1.0, 0.0)
    np.testing.assert_array_equal(state.pose, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(out.pose, state.pose)
    np.testing.assert_array_equal(out.twist, state.twist)
    assert out is not state


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"mass": 0.0}, r"mass must be .*> 0 kg"),
        ({"mass": -1.0}, r"mass must be .*> 0 kg"),
        ({"mass": math.nan}, "mass"),
        ({"radius": 0.0}, r"radius must be .*> 0 m"),
        ({"radius": math.inf}, "radius"),
        ({"gravity": -9.81}, r"gravity must be .*>= 0 m/s2"),
        ({"gravity": math.nan}, "gravity"),
        ({"mass": "heavy"}, "mass"),
    ],
)
def test_invalid_parameters_raise(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        DiscParameters(**{"mass": 5.0, "radius": 0.05, **kwargs})


def test_zero_gravity_allowed():
    assert DiscParameters(mass=5.0, radius=0.05, gravity=0.0).weight == 0.0


def test_invalid_inputs_raise():
    state = DiscState()
    with pytest.raises(ValueError, match="dt"):
        step(PARAMS, state, (0.0, 0.0, 0.0), 0.0, -1e-3)
    with pytest.raises(ValueError, match="dt"):
        step(PARAMS, state, (0.0, 0.0, 0.0), 0.0, math.nan)
    with pytest.raises(ValueError, match="contact_wrench"):
        step(PARAMS, state, (0.0, 0.0), 0.0, 1e-3)
    with pytest.raises(ValueError, match="contact_wrench"):
        step(PARAMS, state, (0.0, math.inf, 0.0), 0.0, 1e-3)
    with pytest.raises(ValueError, match="actuator_force"):
        step(PARAMS, state, (0.0, 0.0, 0.0), math.nan, 1e-3)
    with pytest.raises(TypeError, match="state"):
        step(PARAMS, (0, 0, 0), (0.0, 0.0, 0.0), 0.0, 1e-3)
    with pytest.raises(ValueError, match="pose"):
        DiscState(pose=[0.0, 0.0], twist=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="twist"):
        DiscState(twist=[0.0, math.nan, 0.0])
    with pytest.raises(ValueError, match="twist"):
        rim_velocity((1.0, 2.0), (0.0, 0.0))
    with pytest.raises(ValueError, match="r_cp"):
        rim_velocity((1.0, 2.0, 3.0), np.zeros((4, 3)))


@pytest.mark.parametrize("dt, message", [(1e300, r"pose must be finite after the step, but a step of dt = 1e\+300 s "
                                                 r"overflows it"),
                                         (1e160, r"pose must be finite after the step, but a step of dt = 1e\+160 s"),
                                         (1e154, r"pose must be 3 finite numbers")])
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_a_step_that_overflows_is_a_value_error(dt, message):
    with pytest.raises(ValueError, match=message):
        step(PARAMS, DiscState(), (0.0, 49.05, 0.0), 1.0, dt)
