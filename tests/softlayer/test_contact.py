"""The penalty interface: detection (eq. 4), compression-only normal law, friction stick/slip/stick,
the disc wrench of eqs. (10)-(11), and its derivatives against finite differences."""
import numpy as np
import pytest

from softroll.softlayer import ContactModes, ContactParameters, ContactState, DiscMotion, NodeMotion, evaluate_contact
from softroll.softlayer.contact import node_gains

R = 0.05
AREA = 4.0e-5                                       # tributary contact area of each node [m^2]
P = ContactParameters(k_normal=1e6 / AREA, r_normal=2.0 / AREA, k_tangential=5e5 / AREA, r_tangential=1.5 / AREA,
                      mu_static=0.8, mu_kinetic=0.6)
K_N, R_N, K_T, R_T = (float(g) for g in node_gains(P, AREA))      # per node: 1e6 N/m, 2 N s/m, 5e5 N/m, 1.5 N s/m


def _eval(X, V=None, pose=(0.0, R, 0.0), twist=(0, 0, 0), X_prev=None, pose_prev=None, state=None, params=P,
          modes=None):
    X = np.atleast_2d(np.asarray(X, float))
    V = np.zeros_like(X) if V is None else np.atleast_2d(V)
    nodes = NodeMotion(X, V, X if X_prev is None else X_prev, np.full(len(X), AREA))
    disc = DiscMotion(pose, twist, pose if pose_prev is None else pose_prev)
    return evaluate_contact(params, R, nodes, disc, ContactState.empty(len(X)) if state is None else state,
                            modes=modes)


def test_detection_at_the_edge_of_the_disc():
    # nodes on a circle of radius R (1 +- 1e-9) about the centre, all around the lower rim
    angles = np.linspace(-np.pi * 0.9, -np.pi * 0.1, 9)
    rim = np.column_stack([np.cos(angles), np.sin(angles)])
    inside = _eval(rim * R * (1 - 1e-9) + [0.0, R])
    outside = _eval(rim * R * (1 + 1e-9) + [0.0, R])
    assert inside.state.active.all() and not outside.state.active.any()
    assert np.all(outside.force == 0) and np.all(outside.wrench == 0)
    # force on each node is along its outward normal n = (X - c) / |X - c| with magnitude k delta
    np.testing.assert_allclose(inside.force, K_N * R * 1e-9 * rim, rtol=1e-5)


def test_normal_force_is_compression_only_and_damped():
    X = [[0.0, 1e-4]]                               # 0.1 mm penetration straight below the centre
    still = _eval(X)
    assert still.normal[0] == pytest.approx(K_N * 1e-4)
    assert still.wrench[1] == pytest.approx(K_N * 1e-4)           # the disc is pushed up
    closing = _eval(X, V=[[0.0, 0.01]])                                   # node moving up into the disc
    assert closing.normal[0] == pytest.approx(K_N * 1e-4 + R_N * 0.01)
    opening = _eval(X, V=[[0.0, -1000.0]])                                # fast separation: no adhesion
    assert opening.normal[0] == 0.0 and not opening.state.active[0]


def _slide(slip_per_step, steps, start_state=None):
    """A node under the disc, pressed by 100 N, while the disc moves tangentially by slip_per_step."""
    X = np.array([[0.0, 1e-4]])
    state = ContactState.empty(1) if start_state is None else start_state
    forces, sliding = [], []
    pose = np.array([0.0, R, 0.0])
    for _ in range(steps):
        new_pose = pose + [slip_per_step, 0.0, 0.0]
        X_now = X + [new_pose[0], 0.0]
        # the node stays under the centre, but over the step it moved by nothing while the disc moved
        res = _eval(X_now, pose=new_pose, X_prev=X_now, pose_prev=pose, state=state)
        state, pose = res.state, new_pose
        forces.append(res.tangential[0])
        sliding.append(bool(res.state.sliding[0]))
    return np.array(forces), sliding, state


def test_friction_stick_then_slip_then_stick_again():
    f_n = K_N * 1e-4                          # 100 N
    # stick: the spring loads linearly with the relative tangential displacement
    forces, sliding, state = _slide(1e-5, 30)
    k = np.flatnonzero(np.array(sliding))[0]         # first slipping step
    # the first step makes the contact with a relaxed spring; each later step loads it by k_t * slip
    np.testing.assert_allclose(forces[:k], K_T * 1e-5 * np.arange(k), atol=1e-9)
    assert forces[k - 1] <= P.mu_static * f_n < K_T * 1e-5 * k
    # slip: kinetic friction along the relative motion; the spring is held at the slip limit
    np.testing.assert_allclose(forces[k:], P.mu_kinetic * f_n)
    assert state.elongation[0] == pytest.approx(P.mu_kinetic * f_n / K_T)
    # back to stick when the relative motion reverses: no jump, the spring unloads from the limit
    back, sliding_back, _ = _slide(-1e-6, 3, state)
    assert not any(sliding_back)
    np.testing.assert_allclose(back, P.mu_kinetic * f_n - K_T * 1e-6 * np.arange(1, 4))


def test_new_contact_starts_with_a_relaxed_tangential_spring():
    state = ContactState(np.array([False]), np.array([False]), np.array([3e-4]))
    res = _eval([[0.0, 1e-4]], state=state)
    assert res.tangential[0] == 0.0


def test_imposed_modes_override_the_laws_which_natural_still_reports():
    X = [[0.0, 1e-4]]
    one = np.ones(1, bool)
    slipping = _eval(X, twist=(0.1, 0.0, 0.0), modes=ContactModes(one, ~one, np.array([-1.0]), np.array([0.5])))
    assert slipping.natural.touching[0] and slipping.natural.sticking[0] and slipping.within_bound[0]
    assert slipping.state.sliding[0] and slipping.tangential[0] == pytest.approx(-0.5 * slipping.normal[0])
    apart = _eval(X, modes=ContactModes(~one, ~one, np.zeros(1), np.array([0.6])))
    assert apart.normal[0] == 0.0 and not apart.state.active[0] and apart.natural.touching[0]


def test_wrench_rolling_sign_and_moment_arm():
    # disc moving +x without turning drags the node under it forward; the reaction turns the disc clockwise
    X = np.array([[0.0, 1e-4]])
    res = _eval(X, twist=(0.1, 0.0, 0.0))
    assert res.tangential[0] > 0 and res.wrench[0] < 0 and res.wrench[2] < 0
    assert res.wrench[2] == pytest.approx(-res.tangential[0] * (R - 1e-4), rel=1e-12)


@pytest.mark.parametrize("elongation", [1e-6, 2e-3])          # sticking and slipping nodes
def test_derivatives_match_finite_differences(elongation):
    rng = np.random.default_rng(1)
    m = 7
    X = np.column_stack([np.linspace(-4e-3, 4e-3, m), rng.normal(2e-4, 1e-5, m)])
    V = rng.normal(0.0, 1e-2, (m, 2))
    pose = np.array([1e-4, R, 0.2])
    twist = np.array([0.1, -0.02, -2.0])
    X_prev = X - rng.normal(0.0, 1e-7, (m, 2))
    pose_prev = pose - [1e-6, -1e-6, 2e-5]
    state = ContactState(np.ones(m, bool), np.zeros(m, bool), rng.normal(0.0, elongation, m))
    res = _eval(X, V, pose, twist, X_prev, pose_prev, state)
    assert res.state.sliding.any() == (elongation > 1e-4)

    def flat(X=X, V=V, pose=pose, twist=twist):
        r = _eval(X, V, pose, twist, X_prev, pose_prev, state)
        return np.concatenate([r.force.ravel(), r.wrench])

    def check(perturb, h, analytic):
        numeric = (flat(**perturb(h)) - flat(**perturb(-h))) / (2 * h)
        assert np.abs(numeric - analytic).max() <= 1e-5 * np.abs(analytic).max()

    eye, zero = np.eye(3), np.zeros((3, 3))
    for gain in (0.0, 2e3):   # node displacements u: X = X0 + u, V = V0 + gain u
        d_u = res.dfdX + gain * res.dfdV
        dW_du = res.wrench_jacobians(d_u, res.force_jacobian(eye, zero), eye)[0].reshape(3, m, 2)
        for k in range(2):    # a common shift of all nodes: per-node Jacobians summed for the wrench
            e = np.eye(2)[k]
            check(lambda h: dict(X=X + h * e, V=V + gain * h * e), 1e-9,
                  np.concatenate([d_u[:, :, k].ravel(), dW_du[:, :, k].sum(1)]))
    for name, base, P_, T_, h in (("pose", pose, eye, zero, 1e-9), ("twist", twist, zero, eye, 1e-7)):
        d_z = res.force_jacobian(P_, T_)              # z = the pose, or the twist
        dW_dz = res.wrench_jacobians(res.dfdX, d_z, P_)[1]
        for k in range(3):
            check(lambda h: {name: base + h * eye[k]}, h, np.concatenate([d_z[:, :, k].ravel(), dW_dz[:, k]]))


def test_parameter_errors_name_the_parameter():
    with pytest.raises(ValueError, match="mu_kinetic must be >= 0 and <= mu_static = 0.8, got 0.9"):
        ContactParameters(mu_kinetic=0.9)
    with pytest.raises(ValueError, match="k_normal must be > 0 N/m3"):
        ContactParameters(k_normal=0.0)
    with pytest.raises(ValueError, match="r_tangential must be >= 0 N.s/m3"):
        ContactParameters(r_tangential=-1.0)


def test_gains_are_per_unit_area():
    """A node carries the per-area law over its tributary area: forces and spring energy scale with it."""
    areas = np.array([AREA, 0.5 * AREA, 3.0 * AREA])
    X = np.array([[-1e-3, 1e-4], [0.0, 1e-4], [1e-3, 1e-4]])
    pose = (0.0, R, 0.0)
    nodes = NodeMotion(X, np.zeros_like(X), X, areas)
    res = evaluate_contact(P, R, nodes, DiscMotion(pose, (0, 0, 0), pose), ContactState.empty(3))
    penetration = R - np.hypot(X[:, 0], X[:, 1] - R)
    # R - dist amplifies the few ulps of dist (a sqrt of squares there, hypot here) by R / penetration = 556: 4 eps
    # times that; the energy's squares double it
    rel = 4 * np.finfo(float).eps * R / penetration.min()
    np.testing.assert_allclose(res.normal, P.k_normal * areas * penetration, rtol=rel)
    assert res.spring_energy == pytest.approx(0.5 * P.k_normal * float(areas @ penetration**2), rel=2 * rel)
    gains = node_gains(P, areas)
    np.testing.assert_allclose(gains.r_tangential, P.r_tangential * areas)


def test_default_gains_keep_the_former_per_node_values_at_nx_200():
    """2e6 N/m and 1 N s/m per node of 1.25 mm x 35.52 mm (the former per-node defaults), to 1e-11."""
    from softroll.softlayer import LayerModel
    area = LayerModel().top_area
    interior = node_gains(ContactParameters(), area[1:-1])
    np.testing.assert_allclose(interior.k_normal, 2e6, rtol=2e-12)
    np.testing.assert_allclose(interior.k_tangential, 2e6, rtol=2e-12)
    np.testing.assert_allclose(interior.r_normal, 1.0, rtol=2e-12)
    np.testing.assert_allclose(interior.r_tangential, 1.0, rtol=2e-12)
    ends = node_gains(ContactParameters(), area[[0, -1]])
    np.testing.assert_allclose(ends.k_normal, 1e6, rtol=2e-12)            # half an element at each end
