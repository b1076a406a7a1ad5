"""The solve_ivp formulation of Case 2 used by benchmarks/bench_reference.py: its right-hand side is at rest
at the static equilibrium, its analytic Jacobian matches finite differences, and the mass-scaled BDF takes
the same steps as scipy's plain BDF."""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.integrate import solve_ivp
from scipy.linalg import expm

_path = Path(__file__).resolve().parents[2] / "benchmarks" / "ivp_model.py"
_spec = importlib.util.spec_from_file_location("ivp_model", _path)
ivp = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("ivp_model", ivp)      # dataclasses look the module up
_spec.loader.exec_module(ivp)


@pytest.fixture(scope="module")
def model_and_rest():
    model = ivp.IvpRollModel()
    return model, model.initial_state()


def test_static_equilibrium_is_a_rest_point(model_and_rest):
    model, y0 = model_and_rest
    assert model.active.sum() >= 3 and model.consistent(y0) == []
    u_dot, v_dot, q_dot, qd_dot, s_dot = model.split(model.rhs(0.0, y0))
    weight = model.config.disc.weight
    np.testing.assert_array_equal(u_dot, 0.0)
    assert np.abs(model.model.mass @ v_dot).max() < 1e-8 * weight           # nodal force balance [N]
    assert np.abs(qd_dot[:2]).max() < 1e-7 * model.config.disc.gravity       # disc: contact carries the weight
    assert np.abs(s_dot).max() == 0.0


def test_jacobian_matches_finite_differences(model_and_rest):
    model, y0 = model_and_rest
    active, sliding, sign = model.active.copy(), model.sliding.copy(), model.sign.copy()
    rng = np.random.default_rng(1)
    y = y0.copy()
    y[model.n:2 * model.n] = 1e-3 * rng.standard_normal(model.n)            # layer moving
    y[model.iqd:model.iqd + 3] = (0.05, 1e-3, -1.0)                         # disc rolling
    idx = np.flatnonzero(active)
    y[model.i_s + idx] += 1e-7
    model.sliding[idx[0]], model.sign[idx[0]] = True, 1.0                   # one node slipping
    try:
        J = model.jac_scaled(0.1, y).toarray()
        S = model.scaling()
        cols = np.concatenate([model.top[idx].ravel(), model.n + model.top[idx].ravel(),
                               np.arange(model.iq, model.iq + 6), model.i_s + idx, [3, model.n + 5]])
        for j in cols:
            e = np.zeros(model.size)
            e[j] = 1e-7 * abs(y[j]) + 1e-10
            fd = S @ ((model.rhs(0.1, y + e) - model.rhs(0.1, y - e)) / (2 * e[j]))
            np.testing.assert_allclose(J[:, j], fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max() + 1e-12,
                                       err_msg=f"column {j}")
        dense = model.jac_dense(0.1, y)
        np.testing.assert_allclose(S @ dense[:, cols], J[:, cols], atol=1e-9 * np.abs(J).max())
    finally:
        model.active, model.sliding, model.sign = active, sliding, sign


def test_mass_matrix_bdf_equals_plain_bdf_and_exact_solution():
    # S y' = A y with a banded SPD S: the exact solution is expm(t S^-1 A) y0
    n = 12
    S = sp.diags([np.full(n - 1, 0.3), np.full(n, 2.0), np.full(n - 1, 0.3)], [-1, 0, 1], format="csc")
    A = sp.diags([np.full(n - 1, 1.0), np.full(n, -50.0), np.full(n - 1, 1.0)], [-1, 0, 1], format="csc")
    Sinv_A = np.linalg.solve(S.toarray(), A.toarray())
    y0 = np.linspace(1.0, 2.0, n)
    fun = lambda t, y: Sinv_A @ y  # noqa: E731
    opts = dict(t_span=(0.0, 0.2), y0=y0, rtol=1e-8, atol=1e-10)
    plain = solve_ivp(fun, method="BDF", jac=lambda t, y: Sinv_A, **opts)
    scaled = solve_ivp(fun, method=ivp.MassMatrixBDF, jac=lambda t, y: A, scaling=S, **opts)
    assert plain.nfev == scaled.nfev and plain.nlu == scaled.nlu
    np.testing.assert_allclose(scaled.y, plain.y, rtol=1e-7, atol=1e-10)   # roundoff only
    np.testing.assert_allclose(scaled.y[:, -1], expm(0.2 * Sinv_A) @ y0, rtol=1e-5)
