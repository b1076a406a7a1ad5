"""The C-, I- and R-fields of the multibond graph: FE stiffness, mass and damping matrices.

Q4 elements with bilinear shape functions and 2 x 2 Gauss quadrature, eq. (2):
K^e = b ∫∫ B^T D B |J| dξ dη in plane stress. Assembly is vectorised over elements and returns
scipy CSR matrices over all DOFs of the mesh (constraints are applied by the caller).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .mesh import QuadMesh

__all__ = ["plane_stress_matrix", "stiffness_matrix", "mass_matrix", "rayleigh_damping"]

_GAUSS = np.array([-1.0, 1.0]) / np.sqrt(3.0)
_XI = np.array([-1.0, 1.0, 1.0, -1.0])   # reference-node coordinates, counter-clockwise
_ETA = np.array([-1.0, -1.0, 1.0, 1.0])


def plane_stress_matrix(youngs_modulus: float, poisson_ratio: float) -> np.ndarray:
    """Material matrix D [Pa] relating (eps_xx, eps_yy, gamma_xy) to (s_xx, s_yy, s_xy)."""
    e, nu = youngs_modulus, poisson_ratio
    return e / (1.0 - nu**2) * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, (1.0 - nu) / 2.0]])


def _quadrature(mesh: QuadMesh):
    """Yield (N (4,), B (n_el, 3, 8), detJ (n_el,)) at each Gauss point (unit weights)."""
    coords = mesh.nodes[mesh.elements]                      # (n_el, 4, 2)
    for xi in _GAUSS:
        for eta in _GAUSS:
            shape = 0.25 * (1 + _XI * xi) * (1 + _ETA * eta)
            dshape = 0.25 * np.array([_XI * (1 + _ETA * eta), _ETA * (1 + _XI * xi)])   # (2, 4)
            jac = np.einsum("an,enc->eac", dshape, coords)  # (n_el, 2, 2): d(x, y)/d(xi, eta)
            det = np.linalg.det(jac)
            if np.any(det <= 0):
                raise ValueError("mesh has an inverted or degenerate element (det J <= 0)")
            grad = np.linalg.solve(jac, np.broadcast_to(dshape, jac.shape[:1] + dshape.shape))  # dN/d(x, y)
            b = np.zeros((len(coords), 3, 8))
            b[:, 0, 0::2] = grad[:, 0]
            b[:, 1, 1::2] = grad[:, 1]
            b[:, 2, 0::2] = grad[:, 1]
            b[:, 2, 1::2] = grad[:, 0]
            yield shape, b, det


def _assemble(mesh: QuadMesh, element_matrices: np.ndarray) -> sp.csr_matrix:
    dofs = mesh.element_dofs
    rows = np.repeat(dofs, 8, axis=1).ravel()
    cols = np.tile(dofs, (1, 8)).ravel()
    return sp.csr_matrix((element_matrices.ravel(), (rows, cols)), shape=(mesh.n_dofs, mesh.n_dofs))


def stiffness_matrix(mesh: QuadMesh, youngs_modulus: float, poisson_ratio: float, width: float) -> sp.csr_matrix:
    """C-field: plane-stress stiffness K [N/m] by eq. (2), out-of-plane thickness ``width`` [m]."""
    d = plane_stress_matrix(youngs_modulus, poisson_ratio)
    # optimize: contracted pairwise (D B first), some 15x quicker than einsum's one loop over all five indices
    ke = sum(np.einsum("eki,kl,elj,e->eij", b, d, b, det, optimize=True) for _, b, det in _quadrature(mesh))
    return _assemble(mesh, width * ke)


def mass_matrix(mesh: QuadMesh, density: float, width: float, lumped: bool = False) -> sp.csr_matrix:
    """I-field: consistent mass M [kg] (or its row-sum lumped diagonal), density [kg/m3], width [m]."""
    me = np.zeros((len(mesh.elements), 8, 8))
    for shape, _, det in _quadrature(mesh):
        nn = np.outer(shape, shape)
        me[:, 0::2, 0::2] += nn * det[:, None, None]
        me[:, 1::2, 1::2] += nn * det[:, None, None]
    m = _assemble(mesh, density * width * me)
    if lumped:
        m = sp.diags(np.asarray(m.sum(axis=1)).ravel(), format="csr")
    return m


def rayleigh_damping(mass: sp.spmatrix, stiffness: sp.spmatrix, alpha: float, beta: float) -> sp.csr_matrix:
    """R-field: Rayleigh damping C = alpha M + beta K [N s/m], alpha [1/s], beta [s]."""
    return (alpha * mass + beta * stiffness).tocsr()
