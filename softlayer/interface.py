"""Implicit solution of the contact interface on a condensed layer.

Within one implicit step the layer is linear, so its top-surface displacement is
``u_top = u_free + G f`` with the free response ``u_free`` and the compliance ``G`` of the step operator
(see ``CondensedOperator``). Only the candidate nodes near the disc carry contact forces, so Newton's
method runs on their displacements, plus any disc coordinates ``z`` that are unknown too: none for a
layer stepper driven by the disc's motion, the height for statics, the full pose for the monolithic
reference. The disc's own equations come from a callback.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .contact import ContactResult, ContactState, evaluate_contact
from .parameters import ContactParameters

__all__ = ["ConvergenceError", "DiscUnknowns", "InterfaceSolution", "solve_interface", "candidate_nodes"]


class ConvergenceError(RuntimeError):
    """Newton's method on the contact interface did not converge."""


@dataclass
class DiscUnknowns:
    """Disc pose and twist as affine functions of k unknowns z: pose = pose0 + P z, twist = twist0 + T z.

    ``residual(z, wrench, dW_du, dW_dz)`` returns the disc equations' residual (k,) and their Jacobians
    with respect to the node displacements (k, 2m) and to z (k, k).
    """

    pose0: np.ndarray
    twist0: np.ndarray
    P: np.ndarray
    T: np.ndarray
    residual: Callable
    z0: np.ndarray


@dataclass
class InterfaceSolution:
    u: np.ndarray            # (m, 2) displacement of the candidate nodes [m]
    z: np.ndarray            # (k,) disc unknowns
    contact: ContactResult
    iterations: int


def candidate_nodes(positions: np.ndarray, centre, radius: float, margin: float) -> np.ndarray:
    """Indices of nodes whose distance to the disc centre is below radius + margin [m]."""
    d = np.hypot(positions[:, 0] - centre[0], positions[:, 1] - centre[1])
    return np.flatnonzero(d < radius + margin)


def solve_interface(contact: ContactParameters, radius: float, compliance: np.ndarray, u_free: np.ndarray,
                    X0: np.ndarray, X_prev: np.ndarray, velocity_gain: float, velocity_offset: np.ndarray,
                    state: ContactState, pose_prev, disc: DiscUnknowns, u_guess: Optional[np.ndarray] = None,
                    tol: float = 1e-13, max_iter: int = 40) -> InterfaceSolution:
    """Solve ``u = u_free + G f(u, z)`` and the disc equations for m candidate nodes by Newton's method.

    compliance : (2m, 2m) G [m/N]; u_free : (m, 2) [m]; X0 : (m, 2) undeformed positions [m];
    X_prev : (m, 2) positions at the step start [m]; node velocities are V = velocity_gain u + velocity_offset
    (velocity_gain [1/s], offset (m, 2) [m/s], both zero in statics); state : ContactState at the step start;
    pose_prev : disc pose at the step start; tol : step-size tolerance on u [m] and z.
    """
    m, k = len(X0), len(disc.z0)
    u = (u_free if u_guess is None else u_guess).copy()
    z = np.array(disc.z0, float)
    eye = np.eye(2 * m)
    force_scale = 1.0 / max(float(np.mean(np.diag(compliance))), 1e-300)   # [N/m]: R_u -> a force
    merit_prev, step, alpha = np.inf, None, 1.0
    for iteration in range(1, max_iter + 1):
        pose = disc.pose0 + disc.P @ z
        twist = disc.twist0 + disc.T @ z
        res = evaluate_contact(contact, radius, X0 + u, velocity_gain * u + velocity_offset, X_prev, pose, twist,
                               pose_prev, state)
        r_u = u.ravel() - u_free.ravel() - compliance @ res.force.ravel()
        if k:
            dW_du = (res.dWdX + velocity_gain * res.dWdV).transpose(1, 0, 2).reshape(3, 2 * m)
            dW_dz = res.dWdpose @ disc.P + res.dWdtwist @ disc.T
            r_z, j_zu, j_zz = disc.residual(z, res.wrench, dW_du, dW_dz)
        else:
            r_z = np.zeros(0)
        merit = float(np.sum((force_scale * r_u) ** 2) + np.sum(r_z**2))
        # backtracking: the active set makes the residual only piecewise smooth, so a full step can cycle
        if merit > merit_prev and alpha > 1.0 / 64 and step is not None:
            alpha *= 0.5
            u = u - alpha * step[:2 * m].reshape(m, 2)
            z = z - alpha * step[2 * m:]
            continue
        if step is not None and np.max(np.abs(alpha * step), initial=0.0) < tol:
            return InterfaceSolution(u, z, res, iteration)
        merit_prev, alpha = merit, 1.0
        d_u = res.dfdX + velocity_gain * res.dfdV                       # (m, 2, 2), block diagonal
        du_full = np.zeros((m, 2, m, 2))
        du_full[np.arange(m), :, np.arange(m), :] = d_u
        jac = np.zeros((2 * m + k, 2 * m + k))
        jac[:2 * m, :2 * m] = eye - compliance @ du_full.reshape(2 * m, 2 * m)
        if k:
            d_z = (res.dfdpose @ disc.P + res.dfdtwist @ disc.T).reshape(2 * m, k)
            jac[:2 * m, 2 * m:] = -compliance @ d_z
            jac[2 * m:, :2 * m] = j_zu
            jac[2 * m:, 2 * m:] = j_zz
        try:
            step = np.linalg.solve(jac, -np.concatenate([r_u, r_z]))
        except np.linalg.LinAlgError:
            raise ConvergenceError(f"singular interface Jacobian at Newton iteration {iteration} "
                                   f"({int(res.state.active.sum())} of {m} candidate nodes in contact)") from None
        u = u + step[:2 * m].reshape(m, 2)
        z = z + step[2 * m:]
    raise ConvergenceError(f"contact interface did not converge in {max_iter} Newton iterations "
                           f"(last correction {np.max(np.abs(alpha * step)):.3e}, {m} candidate nodes)")
