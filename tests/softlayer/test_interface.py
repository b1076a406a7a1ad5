"""The condensed contact solve: its Newton Jacobian against finite differences, and the active-set loop."""
import numpy as np
import pytest

from softroll.softlayer import ContactParameters, ContactState, DiscMotion, NodeMotion, evaluate_contact
from softroll.softlayer.interface import DiscLaw, DiscUnknowns, SurfaceStep, solve_interface
from softroll.softlayer.parameters import DEFAULT_NODE_AREA_M2 as AREA

R = 0.05
P = ContactParameters(r_normal=3.0 / AREA, r_tangential=2.0 / AREA)          # 3 and 2 N s/m per node


def _case(m=7, seed=3):
    rng = np.random.default_rng(seed)
    X0 = np.column_stack([np.linspace(-4e-3, 4e-3, m), np.zeros(m)])
    u = np.column_stack([rng.normal(0, 1e-6, m), rng.normal(-2e-4, 1e-5, m)])
    state = ContactState(np.ones(m, bool), np.zeros(m, bool), rng.normal(0.0, 1e-6, m))
    return X0, u, state


def test_disc_jacobians_match_finite_differences():
    """The Newton Jacobian's disc blocks for affine disc unknowns z, pose = pose0 + P z and, as in BDF2,
    twist = twist0 + gain P z, with node velocities V = gain u + offset: d force / dz, d wrench / du and
    d wrench / dz."""
    X0, u, state = _case()
    m, k = len(X0), 2
    rng = np.random.default_rng(5)
    gain, offset = 1500.0, rng.normal(0.0, 1e-3, (m, 2))
    pose0, twist0 = np.array([1e-4, R - 3e-4, 0.2]), np.array([0.1, -0.02, -2.0])
    Pz = rng.normal(0.0, 1.0, (3, k))
    Tz = gain * Pz
    disc = DiscUnknowns(pose0, twist0, Pz, Tz, None, np.zeros(k))
    X_prev, pose_prev = X0 + u - 1e-7, pose0 - 1e-6

    def evaluate(u, z, derivatives=False):
        nodes = NodeMotion(X0 + u, gain * u + offset, X_prev, np.full(m, AREA))
        return evaluate_contact(P, R, nodes, DiscMotion(disc.pose(z), disc.twist(z), pose_prev), state,
                                derivatives=derivatives)

    def flat(u, z):
        res = evaluate(u, z)
        return np.concatenate([res.force.ravel(), res.wrench])

    z = np.zeros(k)
    res = evaluate(u, z, derivatives=True)
    d_u = res.dfdX + gain * res.dfdV
    d_z = res.force_jacobian(Pz, Tz)
    dW_du, dW_dz = res.wrench_jacobians(d_u, d_z, Pz)
    h = 1e-9
    for j in range(k):
        e = h * np.eye(k)[j]
        numeric = (flat(u, z + e) - flat(u, z - e)) / (2 * h)
        analytic = np.concatenate([d_z[:, :, j].ravel(), dW_dz[:, j]])
        np.testing.assert_allclose(numeric, analytic, atol=1e-5 * np.abs(analytic).max())
    for j in range(2 * m):    # one node displacement at a time: the wrench part
        e = h * np.eye(2 * m)[j].reshape(m, 2)
        numeric = (flat(u + e, z) - flat(u - e, z))[2 * m:] / (2 * h)
        np.testing.assert_allclose(numeric, dW_du[:, j], atol=1e-5 * np.abs(dW_du).max())


def test_solution_satisfies_the_condensed_equations_and_disc_balance():
    """A disc pressed by its weight on 7 nodes with a diagonal compliance: u = u_free + G f and F_y = W."""
    X0, _, _ = _case()
    m = len(X0)
    compliance = np.eye(2 * m) * 2e-5
    weight = 60.0

    disc = DiscUnknowns(pose0=np.zeros(3), twist0=np.zeros(3), P=np.array([[0.0], [1.0], [0.0]]),
                        T=np.zeros((3, 1)), law=DiscLaw.force_balance(1, weight), z0=np.array([R - 1e-4]))
    step = SurfaceStep(u_free=np.zeros((m, 2)), X0=X0, X_prev=X0, velocity_gain=0.0, velocity_offset=np.zeros((m, 2)),
                       state=ContactState.empty(m), pose_prev=np.array([0.0, R, 0.0]), area=np.full(m, AREA))
    sol = solve_interface(P, R, compliance, step, disc, tol=1e-15)
    res = sol.contact
    # u ends within Newton's tol (1e-15 m) of the root, where u = G f: the residual is at most (1 + |G df/du|) tol,
    # the forces' gain through the compliance 2e-5 m/N, normal and tangential
    gain = 2e-5 * (P.k_normal + P.k_tangential) * AREA
    np.testing.assert_allclose(sol.u.ravel(), compliance @ res.force.ravel(), atol=(1 + gain) * 1e-15)
    assert res.wrench[1] == pytest.approx(weight, rel=1e-10)
    assert res.state.active.sum() >= 3
