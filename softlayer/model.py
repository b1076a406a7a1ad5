"""The assembled layer: its mesh, its C-, I- and R-fields restricted to the free DOFs, and the
condensation of a linear operator onto the top-surface DOFs where the contact forces act."""
from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.sparse as sp
import scipy.linalg as la

from .fields import mass_matrix, rayleigh_damping, stiffness_matrix
from .mesh import QuadMesh
from .parameters import LayerParameters

__all__ = ["LayerModel", "CondensedOperator"]


class CondensedOperator:
    """A sparse SPD operator A over the free DOFs, factorised once, with its response to unit forces at
    the top-surface DOFs precomputed: ``phi = A^-1 E`` and the top-surface compliance ``G = E^T A^-1 E``.

    The DOF numbering keeps A banded (half-bandwidth about 2 (ny + 2)), so a banded Cholesky factor
    (LAPACK pbtrf/pbtrs through scipy.linalg) solves in O(n b) per right-hand side.
    """

    def __init__(self, matrix: sp.spmatrix, top_dofs: np.ndarray):
        coo = sp.coo_matrix(matrix)
        upper = coo.col >= coo.row
        bandwidth = int(np.max(coo.col[upper] - coo.row[upper]))
        banded = np.zeros((bandwidth + 1, matrix.shape[0]))
        banded[bandwidth + coo.row[upper] - coo.col[upper], coo.col[upper]] = coo.data[upper]   # upper form
        self._factor = (la.cholesky_banded(banded, lower=False), False)
        self.top_dofs = top_dofs                         # (n_top, 2) indices into the free vector
        unit = np.zeros((matrix.shape[0], top_dofs.size))
        unit[top_dofs.ravel(), np.arange(top_dofs.size)] = 1.0
        self.phi = self.solve(unit)                      # (n_free, 2 n_top)
        self.compliance = self.phi[top_dofs.ravel()]     # (2 n_top, 2 n_top)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        return la.cho_solve_banded(self._factor, rhs, check_finite=False)

    def columns(self, nodes: np.ndarray) -> np.ndarray:
        """Column indices of ``phi`` / ``compliance`` for the (x, y) DOFs of the given top nodes."""
        return (2 * np.asarray(nodes)[:, None] + np.arange(2)).ravel()


class LayerModel:
    """The layer of the paper: Q4 mesh, K, M and C = alpha M + beta K on the free DOFs (bottom fixed).

    Attributes: ``mesh``; ``stiffness``, ``mass``, ``damping`` (free x free, CSR) [N/m, kg, N s/m];
    ``top_dofs`` (n_top, 2) free-vector indices of (u_x, u_y) of the top nodes; ``top_positions``
    (n_top, 2) undeformed top-node coordinates [m].
    """

    def __init__(self, params: LayerParameters = LayerParameters()):
        self.params = params
        self.mesh = QuadMesh(params.length, params.thickness, params.nx, params.ny)
        k = stiffness_matrix(self.mesh, params.youngs_modulus, params.poisson_ratio, params.width)
        m = mass_matrix(self.mesh, params.density, params.width, lumped=params.lumped_mass)
        free = self.mesh.free_dofs
        self.stiffness = k[free][:, free].tocsr()
        self.mass = m[free][:, free].tocsr()
        self.damping = rayleigh_damping(self.mass, self.stiffness, params.rayleigh_alpha, params.rayleigh_beta)
        position = np.full(self.mesh.n_dofs, -1)
        position[free] = np.arange(free.size)
        top = self.mesh.top_nodes
        self.top_dofs = np.column_stack([position[2 * top], position[2 * top + 1]])
        self.top_positions = self.mesh.nodes[top]

    @property
    def n_free(self) -> int:
        return self.stiffness.shape[0]

    @property
    def n_top(self) -> int:
        return len(self.top_dofs)

    @cached_property
    def static_operator(self) -> CondensedOperator:
        """K condensed onto the top surface (statics)."""
        return CondensedOperator(self.stiffness, self.top_dofs)

    def elastic_energy(self, u: np.ndarray) -> float:
        """Strain energy u^T K u / 2 [J] of the free displacement vector u [m]."""
        return 0.5 * float(u @ (self.stiffness @ u))

    def kinetic_energy(self, v: np.ndarray) -> float:
        """Kinetic energy v^T M v / 2 [J] of the free velocity vector v [m/s]."""
        return 0.5 * float(v @ (self.mass @ v))
