"""The contact interface's data: the disc's unknowns and equations, one implicit step of the surface nodes,
and the solutions (units on each field). Shared by the numpy solver (``interface_numpy``), the compiled kernel's
calls (``kernel``) and their callers."""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np

from .contact import ContactResult

__all__ = ["NO_DISC_LAW", "ConvergenceError", "DiscLaw", "DiscUnknowns", "InterfaceSolution", "NewtonMatrix",
           "NewtonSolve", "SurfaceSolution", "SurfaceStep", "filled"]


class ConvergenceError(RuntimeError):
    """Newton's method on the contact interface did not converge."""


class DiscLaw(NamedTuple):
    """The k disc equations, linear in the unknowns z and in the wrench W (F_x [N], F_y [N], tau [N m]) of the
    layer on the disc: ``A z + b + B W = 0``, with A (k, k), b (k,), B (k, 3) in the units of the equations
    (N for the monolithic reference's m q'' = W + weight + F_c, whose PD force is linear in the pose)."""

    A: np.ndarray
    b: np.ndarray
    B: np.ndarray

    @classmethod
    def force_balance(cls, component: int, target: float) -> "DiscLaw":
        """One unknown and one equation: W[component] = target (statics: the contact force carries the load)."""
        return cls(np.zeros((1, 1)), np.array([-float(target)]), np.eye(3)[component:component + 1])

    def residual(self, z: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        return self.A @ z + self.b + self.B @ wrench


@dataclass(frozen=True)
class DiscUnknowns:
    """The disc at the step end as affine functions of k unknowns z: pose = pose0 + P z, twist = twist0 + T z.

    pose0 : (3,) [m, m, rad]; twist0 : (3,) [m/s, m/s, rad/s]; P, T : (3, k); z0 : (k,) initial guess;
    law : the DiscLaw of the k disc equations; None when k = 0.
    """

    pose0: np.ndarray
    twist0: np.ndarray
    P: np.ndarray
    T: np.ndarray
    law: Optional[DiscLaw]
    z0: np.ndarray

    @classmethod
    def given(cls, pose, twist) -> "DiscUnknowns":
        """A disc whose pose and twist at the step end are prescribed (k = 0)."""
        none = np.zeros((3, 0))
        return cls(np.asarray(pose, float), np.asarray(twist, float), none, none, None, np.zeros(0))

    def pose(self, z: np.ndarray) -> np.ndarray:
        return self.pose0 + self.P @ z if len(z) else self.pose0

    def twist(self, z: np.ndarray) -> np.ndarray:
        return self.twist0 + self.T @ z if len(z) else self.twist0


@dataclass(frozen=True)
class SurfaceStep:
    """One implicit step of n top-surface nodes (the whole top surface, or the candidates near the disc).

    u_free : (n, 2) free response, the displacement without contact forces [m];
    X0 : (n, 2) undeformed positions [m]; X_prev : (n, 2) positions at the step start [m];
    velocity_gain [1/s], velocity_offset (n, 2) [m/s]: node velocities V = velocity_gain u + velocity_offset
    (both zero in statics); state : ContactState at the step start;
    pose_prev : disc pose at the step start (x [m], y [m], theta [rad]);
    area : (n,) tributary contact area of each node [m^2] (``LayerModel.top_area``).
    """

    u_free: np.ndarray
    X0: np.ndarray
    X_prev: np.ndarray
    velocity_gain: float
    velocity_offset: np.ndarray
    state: ContactState
    pose_prev: np.ndarray
    area: np.ndarray

    def take(self, idx) -> "SurfaceStep":
        """The same step restricted to the nodes idx."""
        return SurfaceStep(self.u_free[idx], self.X0[idx], self.X_prev[idx], self.velocity_gain,
                           self.velocity_offset[idx], self.state.take(idx), self.pose_prev, self.area[idx])


@dataclass(frozen=True)
class InterfaceSolution:
    """u : (m, 2) displacement of the candidate nodes [m]; z : (k,) disc unknowns; contact : the interface at
    (u, z); iterations : Newton iterations in all; rounds : active-set rounds (Newton solves with frozen modes)."""

    u: np.ndarray
    z: np.ndarray
    contact: ContactResult
    iterations: int
    rounds: int = 1


class SurfaceSolution(NamedTuple):
    """The interface solved over the whole top surface (``solve_surface``).

    solution : the InterfaceSolution on the candidates; candidates : their top-node indices (m,);
    u_top : (n_top, 2) top-surface displacement [m]; response : (n_free,) the free-DOF displacement by the
    contact forces, A^-1 E f [m] (the step's displacement is the free response plus this); passes : candidate
    sets tried (more than one when a node outside the first set ended up inside the disc).
    """

    solution: InterfaceSolution
    candidates: np.ndarray
    u_top: np.ndarray
    response: np.ndarray
    passes: int


class NewtonMatrix(NamedTuple):
    """The last factorised Newton matrix J of a frozen-mode solve (``newton_numpy``), over the nt DOFs of the touching
    nodes (in node order) and the k disc unknowns: ``lu``, ``piv`` (LAPACK getrf), its last k rows ``z_rows``
    (k, nt + k) and columns ``z_cols`` (nt + k, k)."""

    lu: np.ndarray
    piv: np.ndarray
    nt: int
    z_rows: np.ndarray
    z_cols: np.ndarray


class NewtonSolve(NamedTuple):
    """A frozen-mode solve: the iterate u (m, 2) [m] and z, the interface there, whether it converged in how many
    iterations, the last factorised Newton matrix, and ``changed`` (m,): the nodes whose modes by the laws
    differ from the frozen ones (``interface_numpy.changed_modes``; all False unless converged)."""

    u: np.ndarray
    z: np.ndarray
    result: ContactResult
    converged: bool
    iterations: int
    linear: Optional[NewtonMatrix]
    changed: np.ndarray


#: the law of a disc with no unknowns (k = 0), as the compiled kernel takes it
NO_DISC_LAW = DiscLaw(np.zeros((0, 0)), np.zeros(0), np.zeros((0, 3)))


def filled(m: int, value: float) -> np.ndarray:
    """An (m,) array of ``value`` (np.full, without its Python-level overhead)."""
    out = np.empty(m)
    out.fill(value)
    return out
