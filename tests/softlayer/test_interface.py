"""The condensed contact solve: its Newton Jacobian against finite differences, and the active-set loop."""
import numpy as np
import pytest

from softlayer import ContactParameters, ContactState, evaluate_contact
from softlayer.interface import DiscUnknowns, _disc_jacobians, solve_interface

R = 0.05
P = ContactParameters(r_normal=3.0, r_tangential=2.0)


def _case(m=7, seed=3):
    rng = np.random.default_rng(seed)
    X0 = np.column_stack([np.linspace(-4e-3, 4e-3, m), np.zeros(m)])
    u = np.column_stack([rng.normal(0, 1e-6, m), rng.normal(-2e-4, 1e-5, m)])
    state = ContactState(np.ones(m, bool), np.zeros(m, bool), rng.normal(0.0, 1e-6, m))
    return X0, u, state


def test_disc_jacobians_match_the_full_derivatives():
    X0, u, state = _case()
    gain = 1500.0
    pose, twist = np.array([1e-4, R - 3e-4, 0.2]), np.array([0.1, -0.02, -2.0])
    res = evaluate_contact(P, R, X0 + u, gain * u, X0 + u - 1e-7, pose, twist, pose - 1e-6, state)
    disc = DiscUnknowns(np.zeros(3), twist - gain * pose, np.eye(3), gain * np.eye(3), None, pose)
    d_u = res.dfdX + gain * res.dfdV
    d_z, dW_du, dW_dz = _disc_jacobians(res, d_u, disc)
    np.testing.assert_allclose(d_z, res.dfdpose + gain * res.dfdtwist, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(dW_du, (res.dWdX + gain * res.dWdV).transpose(1, 0, 2).reshape(3, -1),
                               rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(dW_dz, res.dWdpose + gain * res.dWdtwist, rtol=1e-12, atol=1e-6)


def test_solution_satisfies_the_condensed_equations_and_disc_balance():
    """A disc pressed by its weight on 7 nodes with a diagonal compliance: u = u_free + G f and F_y = W."""
    X0, _, _ = _case()
    m = len(X0)
    compliance = np.eye(2 * m) * 2e-5
    weight = 60.0

    def balance(z, wrench, dW_du, dW_dz):
        return np.array([wrench[1] - weight]), dW_du[1:2], dW_dz[1:2]

    disc = DiscUnknowns(np.zeros(3), np.zeros(3), np.array([[0.0], [1.0], [0.0]]), np.zeros((3, 1)), balance,
                        np.array([R - 1e-4]))
    sol = solve_interface(P, R, compliance, np.zeros((m, 2)), X0, X0, 0.0, np.zeros((m, 2)),
                          ContactState.empty(m), np.array([0.0, R, 0.0]), disc, tol=1e-15)
    res = sol.contact
    np.testing.assert_allclose(sol.u.ravel(), compliance @ res.force.ravel(), atol=1e-14)
    assert res.wrench[1] == pytest.approx(weight, rel=1e-10)
    assert res.state.active.sum() >= 3
