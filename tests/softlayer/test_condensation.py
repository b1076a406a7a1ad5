"""The condensation onto candidate nodes (CondensedOperator), the per-area contact law under refinement and the
active-set release: its compliance blocks and responses against a dense condensation, its pool's bounds, the
tributary areas, a mesh-independent penetration, and O(1) active-set rounds from a contact set of any width."""
import numpy as np
import pytest
import scipy.sparse.linalg as spla

from softroll.softlayer import ContactParameters, LayerModel, LayerParameters, solve_static
from softroll.softlayer.contact import ContactState
from softroll.softlayer.interface import DiscLaw, DiscUnknowns, SurfaceStep, solve_surface, within

R = 0.05
CONTACT = ContactParameters()
EPS = np.finfo(float).eps
NEWTON_TOL = 1e-15      # [m], of the static increments of ``_indent``


def solve_round_off(matrix, solutions) -> float:
    """The round-off bound of a backward-stable solve with the sparse SPD ``matrix``, the columns ``solutions``:
    cond(matrix) eps |x| (the largest column's 2-norm; cond = largest / smallest eigenvalue)."""
    matrix = matrix.tocsc()
    largest = spla.eigsh(matrix, k=1, which="LA", return_eigenvectors=False)[0]
    smallest = spla.eigsh(matrix, k=1, sigma=0.0, which="LM", return_eigenvectors=False)[0]
    return largest / smallest * EPS * np.linalg.norm(np.reshape(solutions, (len(solutions), -1)), axis=0).max()


@pytest.fixture(scope="module")
def small():
    model = LayerModel(LayerParameters(nx=30))
    k = model.stiffness.toarray()
    unit = np.zeros((model.n_free, 2 * model.n_top))
    unit[model.top_dofs.ravel(), np.arange(2 * model.n_top)] = 1.0
    dense = unit.T @ np.linalg.solve(k, unit)                  # E^T K^-1 E over the whole top surface
    return model, dense


def _dofs(nodes):
    return (2 * np.asarray(nodes)[:, None] + np.arange(2)).ravel()


def test_compliance_blocks_match_the_dense_condensation(small):
    model, dense = small
    from softroll.softlayer import CondensedOperator
    op = CondensedOperator(model.stiffness, model.top_dofs)
    rng = np.random.default_rng(0)
    sets = [np.arange(3, 9), np.arange(5, 12), np.array([20, 2, 7]), np.arange(0, 31, 3), np.arange(10, 14)]
    for _ in range(6):                                          # a moving window, then random sets
        sets.append(np.sort(rng.choice(model.n_top, size=rng.integers(1, 12), replace=False)))
    for nodes in sets:
        block = op.compliance(nodes)
        np.testing.assert_allclose(block, dense[np.ix_(_dofs(nodes), _dofs(nodes))], rtol=1e-9,
                                   atol=1e-9 * np.abs(dense).max())
    # the pool stays within 2 |request| + 32 nodes, and only new nodes cost column solves
    assert op._node.size <= 2 * 12 + 32 + 12
    solves = op.column_solves
    op.compliance(sets[-1])
    assert op.column_solves == solves


def _windows_of(op, monkeypatch):
    """The DOF windows [start, stop) on which ``op`` solves its compliance columns, as it does."""
    windows, original = [], op._window_columns
    monkeypatch.setattr(op, "_window_columns", lambda *args: windows.append(args[2:]) or original(*args))
    return windows


@pytest.mark.parametrize("numpy_only", [False, True])
def test_columns_on_a_window_of_the_layer_match_the_dense_condensation(numpy_only, monkeypatch):
    """Compliance columns solved on a window of the DOFs (its Schur complement: the corners that the rest of the
    layer adds, from the factors in both DOF orders) equal those of the dense condensation: in the middle of the
    layer and at either end; then, on a longer layer, as the candidates of a rolling disc move (against LAPACK's
    banded solves over the whole layer); with the compiled kernel and without."""
    from scipy.linalg import lapack
    from softroll.softlayer import CondensedOperator, kernel
    if numpy_only:
        monkeypatch.setattr(kernel, "compiled", None)

    def operator(nx):
        model = LayerModel(LayerParameters(nx=nx))
        a = 1600.0**2 * model.mass + 1600.0 * model.damping + model.stiffness
        return model, a, CondensedOperator(a, model.top_dofs)

    model, a, _ = operator(120)
    unit = np.zeros((model.n_free, 2 * model.n_top))
    unit[model.top_dofs.ravel(), np.arange(2 * model.n_top)] = 1.0
    full = np.linalg.solve(a.toarray(), unit)
    dense = unit.T @ full
    bound = 2 * solve_round_off(a, full)            # the dense solve's and the window's, cond(a) = 79
    for nodes in (np.arange(55, 66), np.arange(0, 9), np.arange(112, 121)):
        op = operator(120)[2]
        windows = _windows_of(op, monkeypatch)
        np.testing.assert_allclose(op.compliance(nodes), dense[np.ix_(_dofs(nodes), _dofs(nodes))], rtol=1e-10,
                                   atol=bound)
        (start, stop), = windows
        assert 4 * (stop - start) <= model.n_free and (start == 0) == (nodes[0] == 0)
        assert (stop == model.n_free) == (nodes[-1] == model.n_top - 1)
    model, a, op = operator(400)
    windows = _windows_of(op, monkeypatch)
    for shift in range(8):                               # a rolling disc: a node or two enters per step
        nodes = np.arange(180 + 2 * shift, 195 + 2 * shift)
        dofs = model.top_dofs[nodes].ravel()
        unit = np.zeros((model.n_free, dofs.size))
        unit[dofs, np.arange(dofs.size)] = 1.0
        full = lapack.dpbtrs(op._factor[0], unit, lower=0)[0]
        whole = full[dofs]
        bound = 2 * solve_round_off(a, full)        # the banded solve's and the window's, cond(a) = 527
        np.testing.assert_allclose(op.compliance(nodes), whole, rtol=1e-10, atol=bound)
    assert len(windows) == 8 and all(0 < start and stop < model.n_free for start, stop in windows)
    assert op._reverse is not None


def test_response_is_one_banded_solve_of_the_top_load(small):
    model, _ = small
    op = model.static_operator
    nodes = np.array([4, 5, 6, 17])
    forces = np.random.default_rng(1).normal(0.0, 1.0, (4, 2))
    load = np.zeros(model.n_free)
    load[model.top_dofs[nodes].ravel()] = forces.ravel()
    expected = spla.spsolve(model.stiffness.tocsc(), load)
    np.testing.assert_allclose(op.response(nodes, forces), expected, rtol=1e-9,
                               atol=2 * solve_round_off(model.stiffness, expected))   # two solves, cond(K) = 116


def test_tributary_areas():
    layer = LayerParameters(nx=200)
    area = LayerModel(layer).top_area
    dx = layer.length / layer.nx
    # a sum of n + 1 positive terms: n eps; each share (x_{i+1} - x_{i-1}) / 2 of linspace's x_i = i dx carries the
    # rounding of x_i, up to i ulps of dx: n eps
    assert area.sum() == pytest.approx(layer.length * layer.width, rel=area.size * EPS)
    np.testing.assert_allclose(area[1:-1], dx * layer.width, rtol=layer.nx * EPS)
    np.testing.assert_allclose(area[[0, -1]], 0.5 * dx * layer.width, rtol=layer.nx * EPS)


def test_penetration_no_longer_shrinks_with_the_mesh():
    """Per-node gains halved the penetration with each refinement; per unit area it is mesh independent."""
    penetration = []
    for nx in (200, 400, 800):
        sol = solve_static(LayerModel(LayerParameters(nx=nx)), CONTACT, R, 0.125, 98.1)
        penetration.append(sol.sinkage - sol.max_deformation)
    assert max(penetration) / min(penetration) - 1 < 0.01


def _indent(model, sink_guess, weight=49.05):
    """The first static increment, the disc lowered by ``sink_guess`` [m] onto the undeformed layer: the nodes
    inside the disc there are the first contact set (too wide when the guess is deep)."""
    op = model.static_operator
    top0, n = model.top_positions, model.n_top
    x = 0.125
    touch = model.params.thickness + R
    y0 = touch - sink_guess

    disc = DiscUnknowns(np.array([x, 0.0, 0.0]), np.zeros(3), np.array([[0.0], [1.0], [0.0]]), np.zeros((3, 1)),
                        DiscLaw.force_balance(1, weight), np.array([y0]))
    step = SurfaceStep(np.zeros((n, 2)), top0, top0, 0.0, np.zeros((n, 2)), ContactState.empty(n),
                       np.array([x, touch, 0.0]), model.top_area)
    near = within(top0, (x, y0), R + 5e-4)
    first = int(np.count_nonzero(np.hypot(top0[:, 0] - x, top0[:, 1] - y0) < R))
    return solve_surface(CONTACT, R, op, step, disc, u_guess=np.zeros((n, 2)), near=near, tol=NEWTON_TOL), first


@pytest.mark.parametrize("nx", [200, 800])
def test_any_excess_of_contact_is_released_in_two_rounds(nx):
    model = LayerModel(LayerParameters(nx=nx))
    results = []
    for sink in (0.4e-3, 0.8e-3, 1.2e-3):             # the true sinkage is 0.39 mm: excess up to 2x the patch
        surface, first = _indent(model, sink)
        sol = surface.solution
        assert sol.rounds <= 2, (sink, sol.rounds)
        results.append((int(sol.contact.state.active.sum()), sol.z[0], first))
    nodes, heights, firsts = zip(*results)
    assert len(set(nodes)) == 1 and np.ptp(heights) <= 2 * NEWTON_TOL     # each converged to within tol of the root
    assert firsts[-1] > 1.8 * nodes[0]                # the widest start was about twice the contact


def test_a_start_too_narrow_finds_the_same_contact():
    model = LayerModel(LayerParameters(nx=800))
    wide, _ = _indent(model, 0.8e-3)
    narrow, first = _indent(model, 0.2e-3)
    assert first < wide.solution.contact.state.active.sum()
    assert narrow.solution.rounds <= 3
    in_contact = [s.candidates[s.solution.contact.state.active] for s in (narrow, wide)]
    np.testing.assert_array_equal(*in_contact)
    assert narrow.solution.z[0] == pytest.approx(wide.solution.z[0], abs=2 * NEWTON_TOL)   # both within tol of it
    assert np.all(narrow.solution.contact.normal >= 0.0)   # no node glued to the disc in tension


def test_static_rounds_do_not_grow_with_the_mesh():
    import softroll.softlayer.statics as statics
    rounds = {}
    real = statics.solve_surface

    def counting(*args, **kwargs):
        surface = real(*args, **kwargs)
        rounds.setdefault(len(args[3].u_free), []).append(surface.solution.rounds)
        return surface

    statics.solve_surface = counting
    try:
        for nx in (200, 800, 1600):
            solve_static(LayerModel(LayerParameters(nx=nx)), CONTACT, R, 0.125, 98.1)
    finally:
        statics.solve_surface = real
    assert all(max(r) <= 2 for r in rounds.values()), rounds


@pytest.mark.slow                       # about 10 s: Table I's heaviest load and 40 reference steps at nx = 3200
def test_nx_3200_statics_and_dynamics_run_in_bounded_memory():
    import tracemalloc
    from dataclasses import replace
    from softroll.monolithic import MonolithicReference
    from softroll.scenarios import RollConfig
    tracemalloc.start()
    try:
        config = RollConfig(stop_time=0.05, snapshot_times=())
        config = replace(config, layer=replace(config.layer, nx=3200))
        ref = MonolithicReference(config.layer, config.contact, config.disc, config.controller())
        ref.start_at_equilibrium(config.x0)
        for _ in range(40):
            ref.step(config.step)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 300e6
    assert ref.layer.last_surface.solution.rounds <= 3
    assert 120 <= ref.layer.contact_node_count <= 160
    static = solve_static(ref.model, CONTACT, R, 0.125, 98.1)
    assert static.contact_nodes > 150
    for op in (ref.model.static_operator, *ref.layer._operators.values()):
        assert op.nbytes < 20e6                     # banded factor and the pool of candidate columns
