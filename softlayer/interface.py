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

__all__ = ["ConvergenceError", "DiscUnknowns", "InterfaceSolution", "solve_interface", "solve_surface", "within"]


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


def within(positions: np.ndarray, centre, distance: float) -> np.ndarray:
    """Mask of the nodes closer than ``distance`` [m] to the disc centre (x, y, ...)."""
    dx, dy = positions[:, 0] - centre[0], positions[:, 1] - centre[1]
    return dx * dx + dy * dy < distance * distance


def solve_surface(contact: ContactParameters, radius: float, operator, u_free: np.ndarray, X0: np.ndarray,
                  X_prev: np.ndarray, velocity_gain: float, velocity_offset: np.ndarray, state: ContactState,
                  pose_prev, disc: DiscUnknowns, u_guess: np.ndarray, near: np.ndarray,
                  tol: float) -> tuple[InterfaceSolution, np.ndarray, np.ndarray]:
    """Solve the interface over the whole top surface, on a candidate set that grows as needed.

    All arrays are over the n_top top nodes: free response ``u_free``, undeformed ``X0`` and start-of-step
    ``X_prev`` positions, ``velocity_offset`` (all (n_top, 2) [m, m/s]), ``state``, the guess ``u_guess``, and
    the initial candidate mask ``near``. ``operator`` is the condensed step operator (a ``CondensedOperator``).
    A node outside the candidate set that ends up inside the disc joins it, and the solve is redone.
    Returns (solution on the candidates, their indices, the top-surface displacement (n_top, 2) [m]).
    """
    near = near.copy()
    while True:
        cand = np.flatnonzero(near)
        cols = operator.columns(cand)
        sol = solve_interface(contact, radius, operator.compliance[np.ix_(cols, cols)], u_free[cand], X0[cand],
                              X_prev[cand], velocity_gain, velocity_offset[cand], state.take(cand), pose_prev, disc,
                              u_guess[cand], tol=tol)
        u_top = u_free + (operator.compliance[:, cols] @ sol.contact.force.ravel()).reshape(-1, 2)
        inside = within(X0 + u_top, disc.pose0 + disc.P @ sol.z, radius) & ~near
        if not inside.any():
            return sol, cand, u_top
        near |= inside


def solve_interface(contact: ContactParameters, radius: float, compliance: np.ndarray, u_free: np.ndarray,
                    X0: np.ndarray, X_prev: np.ndarray, velocity_gain: float, velocity_offset: np.ndarray,
                    state: ContactState, pose_prev, disc: DiscUnknowns, u_guess: Optional[np.ndarray] = None,
                    tol: float = 1e-12, max_iter: int = 40, max_rounds: int = 8) -> InterfaceSolution:
    """Solve ``u = u_free + G f(u, z)`` and the disc equations for m candidate nodes.

    compliance : (2m, 2m) G [m/N]; u_free : (m, 2) [m]; X0 : (m, 2) undeformed positions [m];
    X_prev : (m, 2) positions at the step start [m]; node velocities are V = velocity_gain u + velocity_offset
    (velocity_gain [1/s], offset (m, 2) [m/s], both zero in statics); state : ContactState at the step start;
    pose_prev : disc pose at the step start; tol : step-size tolerance on u [m] and z.

    An active-set method: Newton's method with each node's contact, stick/slip mode and slip direction
    frozen (a smooth problem), starting from the modes at the initial guess; then the modes are updated
    from the solution, at most ``max_rounds`` times, until they agree with the contact and friction laws.
    A node that still toggles is left in contact as frozen, slipping at its friction bound (see below).
    """
    args = (contact, radius, compliance, u_free, X0, X_prev, velocity_gain, velocity_offset, state, pose_prev, disc)
    u = (u_free if u_guess is None else u_guess).copy()
    z = np.array(disc.z0, float)
    iterations = 0
    # start from the modes of the step start (they rarely change within a step), plus the nodes that
    # penetrate at the initial guess, which start sticking
    pose = disc.pose0 + disc.P @ z
    touching = state.active | (np.hypot(*(X0 + u - pose[:2]).T) < radius)
    frozen = (touching, touching & ~(state.active & state.sliding),
              np.where(state.active & state.sliding, np.sign(state.elongation), 0.0),
              np.full(len(X0), contact.mu_kinetic))
    toggled = np.zeros(len(X0), bool)
    for _ in range(max_rounds):
        u, z, res, converged, its = _newton(*args, u, z, frozen, tol, max_iter)
        iterations += its
        if not converged:
            break
        natural = tuple(a.copy() for a in res.natural[:4])
        slipping = natural[0] & ~natural[1]
        changed = (natural[0] != frozen[0]) | (natural[1] != frozen[1]) | (slipping & (natural[2] != frozen[2]))
        if not changed.any():
            return InterfaceSolution(u, z, res, iterations)
        if np.all(toggled[changed]):
            # The laws jump there (the damper term at contact entry; mu_s > mu_k at breakaway; the slip
            # direction at vanishing slip), so this step has no exact solution. Keep contact as frozen and
            # keep friction within its bound without weakening: stick if the trial force is within
            # mu F_N (mu = mu_s from stick, mu_k from slip), else slip at mu F_N along the trial force.
            # Never above the friction bound, and with mu = 0 no tangential force at all.
            natural[0][changed] = frozen[0][changed]
            natural[1][changed] = res.natural[4][changed] & frozen[0][changed]
            was_sliding = state.active & state.sliding
            natural[3][changed] = np.where(was_sliding[changed], contact.mu_kinetic, contact.mu_static)
            u, z, res, converged, its = _newton(*args, u, z, natural, tol, max_iter)
            iterations += its
            if converged:
                return InterfaceSolution(u, z, res, iterations)
            break
        toggled |= changed
        frozen = natural
    raise ConvergenceError(f"contact interface did not converge ({iterations} Newton iterations, "
                           f"{len(X0)} candidate nodes, {int(res.state.active.sum())} in contact)")


def _newton(contact, radius, compliance, u_free, X0, X_prev, velocity_gain, velocity_offset, state, pose_prev,
            disc, u, z, frozen, tol, max_iter):
    """Newton's method with the modes frozen (a smooth problem); returns (u, z, result, converged, iterations).

    Convergence: a correction below ``tol``, or one whose square over the length scale of the nonlinearity
    (the error it leaves) is below ``tol``; the final evaluation then skips the Jacobians.
    """
    m, k = len(X0), len(disc.z0)
    eye = np.eye(2 * m)
    size_prev, final = None, False
    for iteration in range(1, max_iter + 1):
        res = evaluate_contact(contact, radius, X0 + u, velocity_gain * u + velocity_offset, X_prev,
                               disc.pose0 + disc.P @ z, disc.twist0 + disc.T @ z, pose_prev, state, frozen,
                               derivatives=not final, disc_derivatives=k > 0)
        if final:
            return u, z, res, True, iteration
        r_u = u.ravel() - u_free.ravel() - compliance @ res.force.ravel()
        d_u = res.dfdX + velocity_gain * res.dfdV                          # (m, 2, 2) diagonal blocks
        jac = np.empty((2 * m + k, 2 * m + k))
        jac[:2 * m, :2 * m] = eye - np.matmul(compliance.reshape(2 * m, m, 1, 2), d_u).reshape(2 * m, 2 * m)
        if k:
            d_z, dW_du, dW_dz = _disc_jacobians(res, d_u, disc)
            r_z, j_zu, j_zz = disc.residual(z, res.wrench, dW_du, dW_dz)
            jac[:2 * m, 2 * m:] = -compliance @ d_z.reshape(2 * m, k)
            jac[2 * m:, :2 * m] = j_zu
            jac[2 * m:, 2 * m:] = j_zz
        else:
            r_z = np.zeros(0)
        try:
            step = np.linalg.solve(jac, -np.concatenate([r_u, r_z]))
        except np.linalg.LinAlgError:
            raise ConvergenceError(f"singular interface Jacobian at Newton iteration {iteration} "
                                   f"({int(res.state.active.sum())} of {m} candidate nodes in contact)") from None
        u = u + step[:2 * m].reshape(m, 2)
        z = z + step[2 * m:]
        size = float(np.max(np.abs(step), initial=0.0))
        # Newton's error after a step of this size is about size^2 / (length scale of the nonlinearity):
        # the previous step in the quadratic regime, or at least the disc radius (the contact geometry)
        scale = radius if size_prev is None else min(radius, size_prev)
        final = size < tol or size * size / scale < tol
        size_prev = size
    return u, z, res, False, max_iter


def _disc_jacobians(res: ContactResult, d_u: np.ndarray, disc: DiscUnknowns):
    """Derivatives with respect to the disc unknowns z, from the compact terms of ``res``:
    d force_i / dz (m, 2, k), d wrench / d u (3, 2m) and d wrench / dz (3, k); ``d_u`` = d force_i / d u_i."""
    P, T = disc.P, disc.T
    d_z = (-np.matmul(res.dfdX, P[:2]) - np.matmul(res.dfdV, T[:2])
           + res.d_theta[:, :, None] * P[2] + res.d_omega[:, :, None] * T[2])
    arm, f = res.arm, res.force
    lever = np.column_stack([f[:, 1], -f[:, 0]])                       # d(r x f)/dr at fixed f
    moment_u = lever + np.einsum("mi,mij->mj", arm, d_u)
    dW_du = -np.concatenate([d_u.transpose(1, 0, 2).reshape(2, -1), moment_u.reshape(1, -1)], axis=0)
    moment_z = np.einsum("mi,mij->j", arm, d_z) - lever.sum(axis=0) @ P[:2]
    dW_dz = -np.vstack([d_z.sum(axis=0), moment_z])
    return d_z, dW_du, dW_dz
