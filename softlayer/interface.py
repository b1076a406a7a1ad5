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

from .contact import ContactModes, ContactResult, ContactState, DiscMotion, NodeMotion, evaluate_contact
from .parameters import ContactParameters

__all__ = ["ConvergenceError", "DiscUnknowns", "InterfaceSolution", "SurfaceStep", "solve_interface",
           "solve_surface", "within"]


class ConvergenceError(RuntimeError):
    """Newton's method on the contact interface did not converge."""


@dataclass(frozen=True)
class DiscUnknowns:
    """The disc at the step end as affine functions of k unknowns z: pose = pose0 + P z, twist = twist0 + T z.

    pose0 : (3,) [m, m, rad]; twist0 : (3,) [m/s, m/s, rad/s]; P, T : (3, k); z0 : (k,) initial guess;
    residual : ``residual(z, wrench, dW_du, dW_dz)`` returns the disc equations' residual (k,) and their
    Jacobians with respect to the node displacements (k, 2m) and to z (k, k); None when k = 0.
    """

    pose0: np.ndarray
    twist0: np.ndarray
    P: np.ndarray
    T: np.ndarray
    residual: Optional[Callable]
    z0: np.ndarray

    @classmethod
    def given(cls, pose, twist) -> "DiscUnknowns":
        """A disc whose pose and twist at the step end are prescribed (k = 0)."""
        none = np.zeros((3, 0))
        return cls(pose, twist, none, none, None, np.zeros(0))

    def pose(self, z: np.ndarray) -> np.ndarray:
        return self.pose0 + self.P @ z

    def twist(self, z: np.ndarray) -> np.ndarray:
        return self.twist0 + self.T @ z


@dataclass(frozen=True)
class SurfaceStep:
    """One implicit step of n top-surface nodes (the whole top surface, or the candidates near the disc).

    u_free : (n, 2) free response, the displacement without contact forces [m];
    X0 : (n, 2) undeformed positions [m]; X_prev : (n, 2) positions at the step start [m];
    velocity_gain [1/s], velocity_offset (n, 2) [m/s]: node velocities V = velocity_gain u + velocity_offset
    (both zero in statics); state : ContactState at the step start;
    pose_prev : disc pose at the step start (x [m], y [m], theta [rad]).
    """

    u_free: np.ndarray
    X0: np.ndarray
    X_prev: np.ndarray
    velocity_gain: float
    velocity_offset: np.ndarray
    state: ContactState
    pose_prev: np.ndarray

    def take(self, idx) -> "SurfaceStep":
        """The same step restricted to the nodes idx."""
        return SurfaceStep(self.u_free[idx], self.X0[idx], self.X_prev[idx], self.velocity_gain,
                           self.velocity_offset[idx], self.state.take(idx), self.pose_prev)


@dataclass(frozen=True)
class InterfaceSolution:
    """u : (m, 2) displacement of the candidate nodes [m]; z : (k,) disc unknowns; contact : the interface at
    (u, z); iterations : Newton iterations in all."""

    u: np.ndarray
    z: np.ndarray
    contact: ContactResult
    iterations: int


def within(positions: np.ndarray, centre, distance: float) -> np.ndarray:
    """Mask of the nodes closer than ``distance`` [m] to the disc centre (x, y, ...)."""
    dx, dy = positions[:, 0] - centre[0], positions[:, 1] - centre[1]
    return dx * dx + dy * dy < distance * distance


def solve_surface(contact: ContactParameters, radius: float, operator, step: SurfaceStep, disc: DiscUnknowns, *,
                  u_guess: np.ndarray, near: np.ndarray,
                  tol: float) -> tuple[InterfaceSolution, np.ndarray, np.ndarray]:
    """Solve the interface over the whole top surface, on a candidate set that grows as needed.

    ``step`` covers all n_top top nodes, as do the guess ``u_guess`` (n_top, 2) [m] and the initial candidate
    mask ``near``; ``operator`` is the condensed step operator (a ``CondensedOperator``); radius R [m];
    tol : Newton tolerance [m]. A node outside the candidate set that ends up inside the disc joins it, and
    the solve is redone. Returns (solution on the candidates, their indices, the top-surface displacement
    (n_top, 2) [m]).
    """
    near = near.copy()
    while True:
        cand = np.flatnonzero(near)
        cols = operator.columns(cand)
        sol = solve_interface(contact, radius, operator.compliance[np.ix_(cols, cols)], step.take(cand), disc,
                              u_guess=u_guess[cand], tol=tol)
        u_top = step.u_free + (operator.compliance[:, cols] @ sol.contact.force.ravel()).reshape(-1, 2)
        inside = within(step.X0 + u_top, disc.pose(sol.z), radius) & ~near
        if not inside.any():
            return sol, cand, u_top
        near |= inside


def solve_interface(contact: ContactParameters, radius: float, compliance: np.ndarray, step: SurfaceStep,
                    disc: DiscUnknowns, *, u_guess: Optional[np.ndarray] = None, tol: float = 1e-12,
                    max_iter: int = 40, max_rounds: int = 8) -> InterfaceSolution:
    """Solve ``u = u_free + G f(u, z)`` and the disc equations for the m nodes of ``step``.

    compliance : (2m, 2m) G [m/N]; radius R [m]; u_guess : (m, 2) [m] (default u_free);
    tol : step-size tolerance on u [m] and z.

    An active-set method: Newton's method with each node's contact, stick/slip mode and slip direction
    frozen (a smooth problem), starting from the modes at the initial guess; then the modes are updated
    from the solution, at most ``max_rounds`` times, until they agree with the contact and friction laws.
    A node that still toggles is left in contact as frozen, slipping at its friction bound (see below).
    """
    args = (contact, radius, compliance, step, disc)
    state = step.state
    u = (step.u_free if u_guess is None else u_guess).copy()
    z = np.array(disc.z0, float)
    m = len(step.X0)
    iterations = 0
    # start from the modes of the step start (they rarely change within a step), plus the nodes that
    # penetrate at the initial guess, which start sticking
    touching = state.active | (np.hypot(*(step.X0 + u - disc.pose(z)[:2]).T) < radius)
    modes = ContactModes(touching, touching & ~(state.active & state.sliding),
                         np.where(state.active & state.sliding, np.sign(state.elongation), 0.0),
                         np.full(m, contact.mu_kinetic))
    toggled = np.zeros(m, bool)
    for _ in range(max_rounds):
        u, z, res, converged, its = _newton(*args, u, z, modes, tol, max_iter)
        iterations += its
        if not converged:
            break
        natural = ContactModes(*(a.copy() for a in res.natural))
        slipping = natural.touching & ~natural.sticking
        changed = ((natural.touching != modes.touching) | (natural.sticking != modes.sticking)
                   | (slipping & (natural.slip_sign != modes.slip_sign)))
        if not changed.any():
            return InterfaceSolution(u, z, res, iterations)
        if np.all(toggled[changed]):
            # The laws jump there (the damper term at contact entry; mu_s > mu_k at breakaway; the slip
            # direction at vanishing slip), so this step has no exact solution. Keep contact as frozen and
            # keep friction within its bound without weakening: stick if the trial force is within
            # mu F_N (mu = mu_s from stick, mu_k from slip), else slip at mu F_N along the trial force.
            # Never above the friction bound, and with mu = 0 no tangential force at all.
            natural.touching[changed] = modes.touching[changed]
            natural.sticking[changed] = res.within_bound[changed] & modes.touching[changed]
            was_sliding = state.active & state.sliding
            natural.slip_mu[changed] = np.where(was_sliding[changed], contact.mu_kinetic, contact.mu_static)
            u, z, res, converged, its = _newton(*args, u, z, natural, tol, max_iter)
            iterations += its
            if converged:
                return InterfaceSolution(u, z, res, iterations)
            break
        toggled |= changed
        modes = natural
    raise ConvergenceError(f"contact interface did not converge ({iterations} Newton iterations, "
                           f"{m} candidate nodes, {int(res.state.active.sum())} in contact)")


def _newton(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, u, z, modes: ContactModes, tol,
            max_iter):
    """Newton's method with the modes frozen (a smooth problem); returns (u, z, result, converged, iterations).

    Convergence: a correction below ``tol``, or one whose square over the length scale of the nonlinearity
    (the error it leaves) is below ``tol``; the final evaluation then skips the Jacobians.
    """
    m, k = len(step.X0), len(disc.z0)
    gain = step.velocity_gain
    eye = np.eye(2 * m)
    size_prev, final = None, False
    for iteration in range(1, max_iter + 1):
        nodes = NodeMotion(step.X0 + u, gain * u + step.velocity_offset, step.X_prev)
        res = evaluate_contact(contact, radius, nodes, DiscMotion(disc.pose(z), disc.twist(z), step.pose_prev),
                               step.state, modes=modes, derivatives=not final, disc_derivatives=k > 0)
        if final:
            return u, z, res, True, iteration
        r_u = u.ravel() - step.u_free.ravel() - compliance @ res.force.ravel()
        d_u = res.dfdX + gain * res.dfdV                                   # (m, 2, 2) diagonal blocks
        jac = np.empty((2 * m + k, 2 * m + k))
        jac[:2 * m, :2 * m] = eye - np.matmul(compliance.reshape(2 * m, m, 1, 2), d_u).reshape(2 * m, 2 * m)
        if k:
            d_z = res.force_jacobian(disc.P, disc.T)
            dW_du, dW_dz = res.wrench_jacobians(d_u, d_z, disc.P)
            r_z, j_zu, j_zz = disc.residual(z, res.wrench, dW_du, dW_dz)
            jac[:2 * m, 2 * m:] = -compliance @ d_z.reshape(2 * m, k)
            jac[2 * m:, :2 * m] = j_zu
            jac[2 * m:, 2 * m:] = j_zz
        else:
            r_z = np.zeros(0)
        try:
            delta = np.linalg.solve(jac, -np.concatenate([r_u, r_z]))
        except np.linalg.LinAlgError:
            raise ConvergenceError(f"singular interface Jacobian at Newton iteration {iteration} "
                                   f"({int(res.state.active.sum())} of {m} candidate nodes in contact)") from None
        u = u + delta[:2 * m].reshape(m, 2)
        z = z + delta[2 * m:]
        size = float(np.max(np.abs(delta), initial=0.0))
        # Newton's error after a step of this size is about size^2 / (length scale of the nonlinearity):
        # the previous step in the quadratic regime, or at least the disc radius (the contact geometry)
        scale = radius if size_prev is None else min(radius, size_prev)
        final = size < tol or size * size / scale < tol
        size_prev = size
    return u, z, res, False, max_iter

