"""Structured Q4 mesh of the layer, numbered for a small matrix bandwidth.

Nodes are numbered column by column (bottom to top, then left to right), so with nx >> ny the
half-bandwidth of K is about 2 (ny + 2) DOFs. DOF ``2 n`` is u_x of node ``n`` and ``2 n + 1`` is u_y.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .parameters import check_range

__all__ = ["QuadMesh"]


@dataclass(frozen=True)
class QuadMesh:
    """A rectangle [0, length] x [0, thickness] split into nx x ny bilinear quadrilaterals.

    Parameters
    ----------
    length : float — extent along x [m]
    thickness : float — extent along y [m]; y = 0 is the fixed bottom, y = thickness the top surface
    nx, ny : int — elements along x and y
    """

    length: float
    thickness: float
    nx: int
    ny: int

    def __post_init__(self) -> None:
        check_range("length", self.length, "m", gt=0)
        check_range("thickness", self.thickness, "m", gt=0)
        for name in ("nx", "ny"):
            if int(getattr(self, name)) != getattr(self, name) or getattr(self, name) < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")

    def node_id(self, i, j):
        """Node number of column ``i`` (0..nx) and row ``j`` (0..ny)."""
        return np.asarray(i) * (self.ny + 1) + np.asarray(j)

    @cached_property
    def nodes(self) -> np.ndarray:
        """Undeformed node coordinates, shape (n_nodes, 2) [m]."""
        x = np.linspace(0.0, self.length, self.nx + 1)
        y = np.linspace(0.0, self.thickness, self.ny + 1)
        return np.column_stack([np.repeat(x, self.ny + 1), np.tile(y, self.nx + 1)])

    @cached_property
    def elements(self) -> np.ndarray:
        """Element connectivity, counter-clockwise from the lower-left node, shape (nx ny, 4)."""
        i, j = np.meshgrid(np.arange(self.nx), np.arange(self.ny), indexing="ij")
        i, j = i.ravel(), j.ravel()
        return np.column_stack([self.node_id(i, j), self.node_id(i + 1, j),
                                self.node_id(i + 1, j + 1), self.node_id(i, j + 1)])

    @property
    def n_nodes(self) -> int:
        return (self.nx + 1) * (self.ny + 1)

    @property
    def n_dofs(self) -> int:
        return 2 * self.n_nodes

    @cached_property
    def top_nodes(self) -> np.ndarray:
        """Nodes of the top surface, left to right (the candidate contact nodes S_i)."""
        return self.node_id(np.arange(self.nx + 1), self.ny)

    @cached_property
    def top_tributary_length(self) -> np.ndarray:
        """Each top node's share of the surface length [m], (x_{i+1} - x_{i-1}) / 2, half an element at the
        ends; they sum to the length."""
        x = self.nodes[self.top_nodes, 0]
        gaps = np.diff(x)
        share = np.empty_like(x)
        share[0], share[-1] = 0.5 * gaps[0], 0.5 * gaps[-1]
        share[1:-1] = 0.5 * (x[2:] - x[:-2])
        return share

    @cached_property
    def bottom_nodes(self) -> np.ndarray:
        """Nodes of the bottom surface, held by the flow source Sf = 0."""
        return self.node_id(np.arange(self.nx + 1), 0)

    @cached_property
    def fixed_dofs(self) -> np.ndarray:
        return np.sort(np.concatenate([2 * self.bottom_nodes, 2 * self.bottom_nodes + 1]))

    @cached_property
    def free_dofs(self) -> np.ndarray:
        return np.setdiff1d(np.arange(self.n_dofs), self.fixed_dofs)

    @property
    def element_dofs(self) -> np.ndarray:
        """DOFs of each element in the order (u_x, u_y) per node, shape (n_elements, 8)."""
        e = self.elements
        return np.stack([2 * e, 2 * e + 1], axis=-1).reshape(len(e), 8)
