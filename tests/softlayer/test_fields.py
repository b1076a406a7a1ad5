"""The C- and I-fields against scikit-fem's independent assembly, rigid-body modes and total mass."""
import numpy as np
import pytest
import skfem
from skfem.models.elasticity import linear_elasticity

from softroll.softlayer import LayerModel, LayerParameters, QuadMesh, mass_matrix, stiffness_matrix

E, NU, B, RHO = 1.7e6, 0.48, 0.0355, 1100.0


@pytest.fixture(scope="module")
def mesh():
    return QuadMesh(0.25, 0.005, 40, 3)


def _skfem_basis(mesh):
    m = skfem.MeshQuad(mesh.nodes.T.copy(), mesh.elements.T.copy())
    basis = skfem.Basis(m, skfem.ElementVector(skfem.ElementQuad1()), intorder=2)
    perm = np.empty(mesh.n_dofs, int)           # our DOF 2n+c  ->  skfem DOF
    perm[0::2] = basis.nodal_dofs[0]
    perm[1::2] = basis.nodal_dofs[1]
    return basis, perm


def test_stiffness_matches_scikit_fem(mesh):
    lam = E * NU / (1 - NU**2)                  # plane-stress Lamé parameters, by hand
    mu = E / (2 * (1 + NU))
    basis, perm = _skfem_basis(mesh)
    ref = (B * linear_elasticity(lam, mu).assemble(basis)).toarray()[np.ix_(perm, perm)]
    ours = stiffness_matrix(mesh, E, NU, B).toarray()
    assert np.abs(ours - ref).max() <= 1e-10 * np.abs(ref).max()


def test_mass_matches_scikit_fem(mesh):
    @skfem.BilinearForm
    def mass(u, v, w):
        return RHO * B * (u[0] * v[0] + u[1] * v[1])

    basis, perm = _skfem_basis(mesh)
    ref = mass.assemble(basis).toarray()[np.ix_(perm, perm)]
    ours = mass_matrix(mesh, RHO, B).toarray()
    assert np.abs(ours - ref).max() <= 1e-10 * np.abs(ref).max()


def test_rigid_body_modes_of_unconstrained_stiffness(mesh):
    k = stiffness_matrix(mesh, E, NU, B)
    x, y = mesh.nodes.T
    modes = [np.column_stack([np.ones_like(x), 0 * x]), np.column_stack([0 * x, np.ones_like(x)]),
             np.column_stack([-y, x])]
    for mode in modes:
        assert np.abs(k @ mode.ravel()).max() < 1e-9 * abs(k).max()
    eig = np.linalg.eigvalsh(k.toarray())
    assert np.sum(np.abs(eig) < 1e-8 * eig.max()) == 3      # exactly three zero-energy modes


@pytest.mark.parametrize("lumped", [False, True])
def test_total_mass(mesh, lumped):
    m = mass_matrix(mesh, RHO, B, lumped=lumped)
    ones_x = np.zeros(mesh.n_dofs)
    ones_x[0::2] = 1.0
    # a sum of positive terms, each through at most 4 quadrature points, 4 elements, a row's 9 entries and the
    # n_dofs / 2 x entries: fewer than n_dofs roundings of u = eps / 2
    assert ones_x @ (m @ ones_x) == pytest.approx(RHO * B * 0.25 * 0.005, rel=mesh.n_dofs * np.finfo(float).eps)


def test_bottom_is_fixed_and_constrained_stiffness_is_positive_definite():
    model = LayerModel(LayerParameters(nx=20, ny=3))
    assert model.n_free == 2 * 21 * 3
    assert np.linalg.eigvalsh(model.stiffness.toarray()).min() > 0
    assert np.all(model.top_positions[:, 1] == pytest.approx(0.005))


def test_bandwidth_is_small():
    model = LayerModel()
    rows, cols = model.stiffness.nonzero()
    assert np.abs(rows - cols).max() <= 2 * (model.params.ny + 2) + 2
