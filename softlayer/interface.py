"""Implicit solution of the contact interface on a condensed layer.

Within one implicit step the layer is linear, so its top-surface displacement is
``u_top = u_free + G f`` with the free response ``u_free`` and the compliance ``G`` of the step operator
(see ``CondensedOperator``). Only the candidate nodes near the disc carry contact forces, so Newton's
method runs on their displacements, plus any disc coordinates ``z`` that are unknown too: none for a
layer stepper driven by the disc's motion, the height for statics, the full pose for the monolithic
reference. The disc's own equations come from a callback. G is needed only between the candidates (computed
on demand by the operator); the displacement of the rest of the layer is one banded solve of the forces.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np
from scipy.linalg import lapack

from .contact import ContactModes, ContactResult, ContactState, DiscMotion, NodeMotion, evaluate_contact
from . import kernel
from .parameters import ContactParameters

__all__ = ["NO_DISC_LAW", "ConvergenceError", "DiscLaw", "DiscUnknowns", "InterfaceSolution", "KernelContact",
           "SurfaceSolution", "SurfaceStep", "solve_interface", "solve_surface", "within"]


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


def within(positions: np.ndarray, centre, distance: float) -> np.ndarray:
    """Mask of the nodes closer than ``distance`` [m] to the disc centre (x, y, ...)."""
    dx, dy = positions[:, 0] - centre[0], positions[:, 1] - centre[1]
    return dx * dx + dy * dy < distance * distance


def solve_surface(contact: ContactParameters, radius: float, operator, step: SurfaceStep, disc: DiscUnknowns, *,
                  u_guess: np.ndarray, near: np.ndarray, tol: float) -> SurfaceSolution:
    """Solve the interface over the whole top surface, on a candidate set that grows as needed.

    ``step`` covers all n_top top nodes, as do the guess ``u_guess`` (n_top, 2) [m] and the initial candidate
    mask ``near``; ``operator`` is the condensed step operator (a ``CondensedOperator``): the compliance between
    the candidates, and one banded solve for the displacement the contact forces cause; radius R [m];
    tol : Newton tolerance [m]. A node outside the candidate set that ends up inside the disc joins it, and
    the solve is redone. Returns a ``SurfaceSolution``.
    """
    near = near.copy()
    passes = 0
    while True:
        passes += 1
        cand = np.flatnonzero(near)
        sol = solve_interface(contact, radius, operator.compliance(cand), step.take(cand), disc,
                              u_guess=u_guess[cand], tol=tol)
        response = operator.response(cand, sol.contact.force)
        u_top = step.u_free + response[operator.top_dofs]
        inside = within(step.X0 + u_top, disc.pose(sol.z), radius) & ~near
        if not inside.any():
            return SurfaceSolution(sol, cand, u_top, response, passes)
        near |= inside


def solve_interface(contact: ContactParameters, radius: float, compliance: np.ndarray, step: SurfaceStep,
                    disc: DiscUnknowns, *, u_guess: Optional[np.ndarray] = None, tol: float = 1e-12,
                    max_iter: int = 40) -> InterfaceSolution:
    """Solve ``u = u_free + G f(u, z)`` and the disc equations for the m nodes of ``step``: the compiled kernel
    where it is built (``softlayer.kernel``), else ``_solve_interface_numpy``, its specification (see there); both
    give the same solution to round-off."""
    if kernel.compiled is not None:
        solution = _solve_interface_compiled(contact, radius, compliance, step, disc, u_guess, tol, max_iter)
        if solution is not None:
            return solution
    return _solve_interface_numpy(contact, radius, compliance, step, disc, u_guess=u_guess, tol=tol,
                                  max_iter=max_iter)


def _start_modes(contact: ContactParameters, radius: float, step: SurfaceStep, disc: DiscUnknowns, u, z):
    """The frozen modes of the first round: those of the step start (they rarely change within a step), plus the
    nodes that penetrate at the initial guess u, z, which start sticking."""
    state = step.state
    offset = step.X0 + u - disc.pose(z)[:2]
    touching = state.active | ((offset * offset).sum(axis=1) < radius * radius)
    was_sliding = state.active & state.sliding
    return ContactModes(touching, touching & ~was_sliding, np.where(was_sliding, np.sign(state.elongation), 0.0),
                        _filled(len(step.X0), contact.mu_kinetic))


def _solve_interface_compiled(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, u_guess, tol,
                              max_iter) -> Optional[InterfaceSolution]:
    """``_solve_interface_numpy`` in one call of ``softlayer._kernel.interface`` (the arguments of ``_kernel_problem``,
    as ``_newton_compiled``'s); None where the kernel stops at its limit of 3 m + 8 rounds (the numpy solver then
    takes over)."""
    m = len(step.X0)
    u = np.array(step.u_free if u_guess is None else u_guess, float)          # the kernel updates u, z in place
    z = np.array(disc.z0, float)
    modes = _start_modes(contact, radius, step, disc, u, z)
    out = KernelContact(m)
    numbers, arrays = _kernel_problem(contact, radius, compliance, step, disc, modes, u, z, out, tol, max_iter)
    status, iterations, rounds = kernel.compiled.interface(*numbers, arrays)
    if status == _TOO_MANY_ROUNDS:
        return None
    result = out.result(contact.mu_kinetic)
    if status == _SINGULAR:
        raise ConvergenceError(f"singular interface Jacobian in active-set round {rounds} "
                               f"({int(result.state.active.sum())} of {m} candidate nodes in contact)")
    if status != 0:
        raise ConvergenceError(f"contact interface did not converge ({iterations} Newton iterations in {rounds} "
                               f"active-set rounds, {m} candidate nodes, {int(result.state.active.sum())} in contact)")
    return InterfaceSolution(u, z, result, iterations, rounds)


#: softlayer._kernel.interface's statuses besides 0 (converged) and 1 (not converged)
_SINGULAR, _TOO_MANY_ROUNDS = 2, 3


def _solve_interface_numpy(contact: ContactParameters, radius: float, compliance: np.ndarray, step: SurfaceStep,
                           disc: DiscUnknowns, *, u_guess: Optional[np.ndarray] = None, tol: float = 1e-12,
                           max_iter: int = 40) -> InterfaceSolution:
    """Solve ``u = u_free + G f(u, z)`` and the disc equations for the m nodes of ``step``.

    compliance : (2m, 2m) G [m/N]; radius R [m]; u_guess : (m, 2) [m] (default u_free);
    tol : step-size tolerance on u [m] and z.

    An active-set method: Newton's method with each node's contact, stick/slip mode and slip direction
    frozen (a smooth problem), starting from the modes at the initial guess; then the modes are updated
    from the solution until they agree with the contact and friction laws. A node that still toggles is left
    in contact as frozen, slipping at its friction bound (see below), unless it is in tension outside the disc.

    Releasing contact is not left to the rounds alone: where the laws release some nodes (in tension after a
    round), the round's factorised Newton matrix predicts the interface without them, which may put more
    nodes in tension, and those are released too, until the linearised interface has none (each prediction
    costs a few back-substitutions, see ``_predict_release``). A contact set that starts too wide by any
    width is so released in one round, and the next round confirms it. There is no fixed limit on the
    rounds: every round that does not end the solve changes some node that had not changed before (or releases
    one from tension outside the disc, at most twice per node), so there are at most 3 m + 2 (in practice one
    to three).
    """
    args = (contact, radius, compliance, step, disc)
    state = step.state
    u = (step.u_free if u_guess is None else u_guess).copy()
    z = np.array(disc.z0, float)
    m = len(step.X0)
    iterations = 0
    modes = _start_modes(contact, radius, step, disc, u, z)
    was_sliding = state.active & state.sliding
    toggled = np.zeros(m, bool)
    speculative = np.zeros(m, bool)             # released by the prediction of the last round, not by the laws
    excused = np.zeros(m, int)                  # releases from tension outside the disc (see below)
    rounds = 0
    while True:
        rounds += 1
        newton = _newton(*args, u, z, modes, tol, max_iter)
        u, z, res = newton.u, newton.z, newton.result
        iterations += newton.iterations
        if not newton.converged:
            break
        changed = newton.changed
        if not changed.any():
            return InterfaceSolution(u, z, res, iterations, rounds)
        nat = res.natural
        natural = ContactModes(nat.touching.copy(), nat.sticking.copy(), nat.slip_sign.copy(), nat.slip_mu.copy())
        # A node in tension outside the disc is released whether or not it toggled: that is no jump of the law
        # but an overshoot of the contact set (e.g. from a start too narrow), and keeping it would glue the
        # layer to the disc. Twice per node at most, so that the rounds stay finite.
        outside = modes.touching & ~natural.touching & (res.penetration <= 0.0) & (res.normal < 0.0) & (excused < 2)
        if not np.any(changed & (~toggled | outside)):
            # The laws jump there (the damper term at contact entry; mu_s > mu_k at breakaway; the slip
            # direction at vanishing slip), so this step has no exact solution. Keep contact as frozen and
            # keep friction within its bound without weakening: stick if the trial force is within
            # mu F_N (mu = mu_s from stick, mu_k from slip), else slip at mu F_N along the trial force.
            # Never above the friction bound, and with mu = 0 no tangential force at all.
            natural.touching[changed] = modes.touching[changed]
            natural.sticking[changed] = res.within_bound[changed] & modes.touching[changed]
            natural.slip_mu[changed] = np.where(was_sliding[changed], contact.mu_kinetic, contact.mu_static)
            rounds += 1
            newton = _newton(*args, u, z, natural, tol, max_iter)
            iterations += newton.iterations
            if newton.converged:
                return InterfaceSolution(newton.u, newton.z, newton.result, iterations, rounds)
            res = newton.result
            break
        # a node that the laws take back after the prediction released it has not toggled
        toggled |= changed & ~(speculative & natural.touching)
        excused += outside
        release = modes.touching & ~natural.touching
        speculative = np.zeros(m, bool)
        if release.any() and newton.linear is not None:
            # release, besides, the nodes that the linearised interface puts in tension once these are released
            # (the next round checks them like any other)
            speculative = _predict_release(*args, newton, modes, release)
            natural.touching[speculative] = natural.sticking[speculative] = False
        modes = natural
    raise ConvergenceError(f"contact interface did not converge ({iterations} Newton iterations in {rounds} "
                           f"active-set rounds, {m} candidate nodes, {int(res.state.active.sum())} in contact)")


class _Linear(NamedTuple):
    """The last factorised Newton matrix J of a frozen-mode solve (``_newton``), over the nt DOFs of the touching
    nodes (in node order) and the k disc unknowns: ``lu``, ``piv`` (LAPACK getrf), its last k rows ``z_rows``
    (k, nt + k) and columns ``z_cols`` (nt + k, k)."""

    lu: np.ndarray
    piv: np.ndarray
    nt: int
    z_rows: np.ndarray
    z_cols: np.ndarray


class _Newton(NamedTuple):
    """A frozen-mode solve: the iterate u (m, 2) [m] and z, the interface there, whether it converged in how many
    iterations, the last factorised Newton matrix, and ``changed`` (m,): the nodes whose modes by the laws
    differ from the frozen ones (``_changed``; all False unless converged)."""

    u: np.ndarray
    z: np.ndarray
    result: ContactResult
    converged: bool
    iterations: int
    linear: Optional[_Linear]
    changed: np.ndarray


def _changed(natural: ContactModes, modes: ContactModes) -> np.ndarray:
    """The nodes whose contact, stick or slip direction by the laws (``natural``) differ from the frozen ``modes``."""
    slipping = natural.touching & ~natural.sticking
    return ((natural.touching != modes.touching) | (natural.sticking != modes.sticking)
            | (slipping & (natural.slip_sign != modes.slip_sign)))


def _newton(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, u, z, modes: ContactModes, tol,
            max_iter) -> _Newton:
    """Newton's method with the modes frozen: the compiled kernel where it is built (``softlayer.kernel``),
    else ``_newton_numpy``, its specification; both give the same iterates to round-off."""
    if kernel.compiled is None:
        return _newton_numpy(contact, radius, compliance, step, disc, u, z, modes, tol, max_iter)
    return _newton_compiled(contact, radius, compliance, step, disc, u, z, modes, tol, max_iter)


def _newton_compiled(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, u, z,
                     modes: ContactModes, tol, max_iter) -> _Newton:
    """``_newton_numpy`` in one call of ``softlayer._kernel.newton``: the arrays it reads (C-contiguous, float64
    or bool, as the solver builds them; the kernel checks each one's size), then those it fills."""
    m, k = len(step.X0), len(disc.z0)
    n = 2 * int(np.count_nonzero(modes.touching)) + k
    u, z = np.array(u, float), np.array(z, float)            # the kernel updates them in place
    out = KernelContact(m)
    lu, piv = np.empty((n, n), order="F"), np.empty(n, np.intc)
    z_rows, z_cols = np.empty((k, n)), np.empty((n, k))
    numbers, arrays = _kernel_problem(contact, radius, compliance, step, disc, modes, u, z, out, tol, max_iter)
    status, iterations, have_linear = kernel.compiled.newton(
        *numbers, arrays + (lu.reshape(-1, order="F"), piv, z_rows, z_cols))
    result = out.result(contact.mu_kinetic, derivatives=status != 0, disc=True)
    if status == 2:
        raise ConvergenceError(f"singular interface Jacobian at Newton iteration {iterations} "
                               f"({int(result.state.active.sum())} of {m} candidate nodes in contact)")
    linear = _Linear(lu, piv, n - k, z_rows, z_cols) if have_linear else None
    return _Newton(u, z, result, status == 0, iterations, linear, out.changed)


def _kernel_problem(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, modes: ContactModes, u, z,
                    out: "KernelContact", tol, max_iter) -> tuple[tuple, tuple]:
    """The numbers and the arrays (in its argument order) that ``softlayer._kernel.newton`` and ``.interface`` both
    take: the step, the disc, the compliance, the modes (frozen, or the first round's), the iterate u, z (updated
    in place) and ``out``, where the interface comes back. ``newton`` takes its Newton matrix after them."""
    k = len(disc.z0)
    law = disc.law if k else NO_DISC_LAW
    state = step.state
    numbers = (len(step.X0), k, max_iter, contact.k_normal, contact.r_normal, contact.k_tangential,
               contact.r_tangential, contact.mu_static, contact.mu_kinetic, radius, step.velocity_gain, tol)
    arrays = (step.X0, step.u_free, step.X_prev, step.velocity_offset, step.area, state.elongation, step.pose_prev,
              state.active, state.sliding, disc.pose0, disc.twist0, disc.P, disc.T, law.A, law.b, law.B, compliance,
              modes.touching, modes.sticking, modes.slip_sign, modes.slip_mu, u, z, *out.outputs(), out.changed,
              *out.derivative_outputs())
    return numbers, arrays


#: the law of a disc with no unknowns (k = 0), as the compiled kernel takes it
NO_DISC_LAW = DiscLaw(np.zeros((0, 0)), np.zeros(0), np.zeros((0, 3)))


class KernelContact:
    """The arrays in which ``softlayer._kernel`` returns the interface of m nodes (``outputs`` in its argument
    order, the derivatives apart), and the ContactResult over their first ``count`` nodes (``result``). Without
    ``derivatives`` (``advance``, which returns none) the derivatives and the changed-mode flags are None."""

    def __init__(self, m: int, scalars: int = 1, derivatives: bool = True):
        self.force = np.empty(2 * m)
        (self.normal, self.tangential, self.penetration, self.rate, self.slip_velocity, self.elongation,
         self.nat_sign) = np.empty((7, m))
        self.wrench, self.scalars = np.empty(3), np.empty(scalars)      # the spring energy [J] first
        # active, sliding, the laws' touching and sticking, within the friction bound (, modes changed)
        flags = np.empty((6 if derivatives else 5, m), bool)
        self.active, self.sliding, self.nat_touching, self.nat_sticking, self.within = flags[:5]
        self.changed = flags[5] if derivatives else None
        self.dfdX, self.dfdV, self.d_theta, self.d_omega, self.arm = (
            (np.empty(size * m) for size in (4, 4, 2, 2, 2)) if derivatives else (None,) * 5)

    def outputs(self) -> tuple:
        return (self.force, self.normal, self.tangential, self.penetration, self.rate, self.slip_velocity,
                self.active, self.sliding, self.elongation, self.wrench, self.scalars, self.nat_touching,
                self.nat_sticking, self.nat_sign, self.within)

    def derivative_outputs(self) -> tuple:
        return self.dfdX, self.dfdV, self.d_theta, self.d_omega, self.arm

    def result(self, mu_kinetic: float, count: Optional[int] = None, derivatives: bool = False,
               disc: bool = False) -> ContactResult:
        """The ContactResult of the first ``count`` nodes (default all), with the derivatives with respect to the
        nodes where ``derivatives``, and to the disc as well where ``disc``."""
        c = len(self.normal) if count is None else count
        extra = {}
        if derivatives:
            extra = dict(dfdX=self.dfdX[:4 * c].reshape(c, 2, 2), dfdV=self.dfdV[:4 * c].reshape(c, 2, 2))
            if disc:
                extra.update(d_theta=self.d_theta[:2 * c].reshape(c, 2), d_omega=self.d_omega[:2 * c].reshape(c, 2),
                             arm=self.arm[:2 * c].reshape(c, 2))
        return ContactResult(force=self.force[:2 * c].reshape(c, 2), normal=self.normal[:c],
                             tangential=self.tangential[:c], penetration=self.penetration[:c],
                             normal_rate=self.rate[:c], slip_velocity=self.slip_velocity[:c],
                             state=ContactState(self.active[:c], self.sliding[:c], self.elongation[:c]),
                             wrench=self.wrench, spring_energy=float(self.scalars[0]),
                             natural=ContactModes(self.nat_touching[:c], self.nat_sticking[:c], self.nat_sign[:c],
                                                  _filled(c, mu_kinetic)),
                             within_bound=self.within[:c], **extra)


def _newton_numpy(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, u, z, modes: ContactModes,
                  tol, max_iter) -> _Newton:
    """Newton's method with the modes frozen (a smooth problem).

    Only the nodes that touch under the frozen modes carry forces, so the dense system is solved for their
    displacements and z alone; the other nodes' rows of the Newton system are explicit (u = u_free + G f
    with no dependence of f on them), so they follow from the touching nodes' correction, with the same
    iterates as a solve on all m nodes.

    Convergence: a correction below ``tol``, or one whose square over the length scale of the nonlinearity
    (the error it leaves) is below ``tol``; the final evaluation then skips the Jacobians.
    """
    m, k = len(step.X0), len(disc.z0)
    gain = step.velocity_gain
    dofs_t = _pair(np.flatnonzero(modes.touching))          # DOFs of the nodes that carry force
    dofs_n = _pair(np.flatnonzero(~modes.touching))
    nt = dofs_t.size
    g_tt = compliance[np.ix_(dofs_t, dofs_t)]
    g_nt = compliance[np.ix_(dofs_n, dofs_t)]
    u_free = step.u_free.ravel()
    eye = np.eye(nt)
    size_prev, final, linear = None, False, None
    for iteration in range(1, max_iter + 1):
        res = _evaluate_numpy(contact, radius, step, disc, u, z, modes, derivatives=not final)
        if final:
            return _Newton(u, z, res, True, iteration, linear, _changed(res.natural, modes))
        flat, f_t = u.ravel(), res.force.ravel()[dofs_t]
        r_t = flat[dofs_t] - u_free[dofs_t] - g_tt @ f_t
        r_n = flat[dofs_n] - u_free[dofs_n] - g_nt @ f_t
        d_u = res.dfdX + gain * res.dfdV                                   # (m, 2, 2) diagonal blocks
        d_ut = d_u[modes.touching]
        jac = np.empty((nt + k, nt + k))
        jac[:nt, :nt] = eye - _times_blocks(g_tt, d_ut)
        if k:
            d_z = res.force_jacobian(disc.P, disc.T)
            r_z, jac[nt:, :nt], jac[nt:, nt:] = _disc_rows(disc, z, res, d_u, d_z, dofs_t)
            d_zt = d_z.reshape(2 * m, k)[dofs_t]
            jac[:nt, nt:] = -g_tt @ d_zt
        else:
            r_z = np.zeros(0)
        if nt + k == 0:                          # nothing touches and the disc is given: u = u_free
            delta, linear = np.zeros(0), None
        else:
            z_rows, z_cols = jac[nt:].copy(), jac[:, nt:].copy()
            lu, piv, info = lapack.dgetrf(jac)
            if info != 0:
                raise ConvergenceError(f"singular interface Jacobian at Newton iteration {iteration} "
                                       f"({int(res.state.active.sum())} of {m} candidate nodes in contact)")
            linear = _Linear(lu, piv, nt, z_rows, z_cols)
            delta = _lu_solve(linear, -np.concatenate([r_t, r_z]))
        delta_t, delta_z = delta[:nt], delta[nt:]
        d_f = np.matmul(d_ut, delta_t.reshape(-1, 2, 1)).ravel()           # linearised force change
        if k:
            d_f += d_zt @ delta_z
        step_u = np.empty(2 * m)
        step_u[dofs_t] = delta_t
        step_u[dofs_n] = g_nt @ d_f - r_n
        u = u + step_u.reshape(m, 2)
        z = z + delta_z
        size = max(float(np.max(np.abs(step_u), initial=0.0)), float(np.max(np.abs(delta_z), initial=0.0)))
        # Newton's error after a step of this size is about size^2 / (length scale of the nonlinearity):
        # the previous step in the quadratic regime, or at least the disc radius (the contact geometry)
        scale = radius if size_prev is None else min(radius, size_prev)
        final = size < tol or size * size / scale < tol
        size_prev = size
    return _Newton(u, z, res, False, max_iter, linear, np.zeros(m, bool))


def _predict_release(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, newton: _Newton,
                     modes: ContactModes, release: np.ndarray) -> np.ndarray:
    """The nodes, besides ``release``, that the linearised interface puts in tension once those are released.

    ``newton`` is the converged round with the frozen ``modes`` (its state and factorised Newton matrix J over
    its touching nodes S and the disc unknowns). Releasing a set R of S, the Newton system of the others is J
    with R's rows and columns removed and the disc rows and columns replaced (the disc no longer feels R, nor
    R the disc): it is solved through J's factors, A_ss^-1 = B_ss - B_sr B_rr^-1 B_rs with B = J^-1 (a
    back-substitution per DOF of R), and a rank-2k (Woodbury) update for the disc rows and columns. The nodes
    at the edges of the contact whose predicted normal force is negative join R, until none does; the
    linearisation is exact for the linear layer and penalty springs, so the next round mostly confirms the set.
    Each pass costs O(m^2) per released node, against O(m^3) for a round. Returns the mask of the nodes added
    to ``release``.
    """
    lin, u, z = newton.linear, newton.u, newton.z
    m, k = len(step.X0), len(disc.z0)
    nt = lin.nt
    touching = modes.touching                                        # the round's touching set S
    nodes_s = np.flatnonzero(touching)
    released = release.copy()
    gain = step.velocity_gain
    u_free = step.u_free.ravel()
    centre = disc.pose(z)[:2]
    normal = step.X0 + u - centre
    normal /= np.hypot(normal[:, 0], normal[:, 1])[:, None]
    b_cols: dict[int, np.ndarray] = {}                                  # J^-1 e_j for the DOFs j of R
    while True:
        trial = ContactModes(modes.touching & ~released, modes.sticking & ~released, modes.slip_sign,
                             modes.slip_mu)
        keep = touching & ~released                                     # S' = S minus R
        if not keep.any() and k == 0:
            break
        res = _evaluate(contact, radius, step, disc, u, z, trial, derivatives=True)
        dofs_keep = _pair(np.flatnonzero(keep))
        f = res.force.ravel()
        r_u = u.ravel()[dofs_keep] - u_free[dofs_keep] - compliance[np.ix_(dofs_keep, dofs_keep)] @ f[dofs_keep]
        d_u = res.dfdX + gain * res.dfdV
        in_s = np.repeat(keep[nodes_s], 2)                               # S' among J's node DOFs
        s_idx = np.concatenate([np.flatnonzero(in_s), nt + np.arange(k)])
        r_idx = np.flatnonzero(~in_s)
        if k:
            d_z = res.force_jacobian(disc.P, disc.T)
            r_z, j_zu, j_zz = _disc_rows(disc, z, res, d_u, d_z, dofs_keep)
            delta_rows = np.hstack([j_zu, j_zz]) - lin.z_rows[:, s_idx]     # new disc rows minus J's
            z_cols = -compliance[np.ix_(dofs_keep, dofs_keep)] @ d_z.reshape(2 * m, k)[dofs_keep]
            delta_cols = np.vstack([z_cols - lin.z_cols[s_idx[:-k]], np.zeros((k, k))])   # the rest of them
        else:
            r_z = np.zeros(0)
        missing = [j for j in r_idx if j not in b_cols]
        if missing:
            units = np.zeros((nt + k, len(missing)))
            units[missing, np.arange(len(missing))] = 1.0
            b_cols.update(zip(missing, _lu_solve(lin, units).T))
        b_r = np.column_stack([b_cols[j] for j in r_idx]) if r_idx.size else np.zeros((nt + k, 0))
        b_rr = b_r[r_idx]

        def solve_sub(rhs):                      # A_ss x = rhs, A_ss = J with R's rows and columns removed
            padded = np.zeros((nt + k,) + rhs.shape[1:])
            padded[s_idx] = rhs
            y = _lu_solve(lin, padded)
            if not r_idx.size:
                return y[s_idx]
            return y[s_idx] - b_r[s_idx] @ np.linalg.solve(b_rr, y[r_idx])

        try:
            x = solve_sub(-np.concatenate([r_u, r_z]))
            if k:       # Woodbury: the disc rows and columns replaced, A' = A_ss + E_z delta_rows + delta_cols E_z^T
                n_s = s_idx.size
                units = np.zeros((n_s, k))
                units[n_s - k + np.arange(k), np.arange(k)] = 1.0
                left = np.hstack([units, delta_cols])                       # A' = A_ss + left right
                right = np.vstack([delta_rows, units.T])
                a_left = solve_sub(left)
                x = x - a_left @ np.linalg.solve(np.eye(2 * k) + right @ a_left, right @ x)
        except np.linalg.LinAlgError:
            break
        n_keep = dofs_keep.size
        d_f = np.matmul(d_u[keep], x[:n_keep].reshape(-1, 2, 1)).reshape(-1, 2)
        if k:
            d_f += (d_z[keep] @ x[n_keep:])
        f_normal = np.zeros(m)
        f_normal[keep] = np.einsum("ij,ij->i", normal[keep], res.force[keep] + d_f)
        # release the nodes in tension at the edges of the contact (a node inside may be held in tension only by
        # its neighbours outside it, and come into compression once they go)
        inner = np.zeros(m, bool)
        inner[1:-1] = keep[:-2] & keep[2:]
        tension = keep & ~inner & (f_normal < 0.0)
        if not tension.any():
            break
        released |= tension
    return released & ~release


def _evaluate(contact, radius, step: SurfaceStep, disc: DiscUnknowns, u, z, modes, derivatives: bool):
    """The interface at (u, z) under ``modes``: ``softlayer._kernel.evaluate`` where it is built, else
    ``_evaluate_numpy``, the same law (``evaluate_contact``)."""
    if kernel.compiled is None:
        return _evaluate_numpy(contact, radius, step, disc, u, z, modes, derivatives)
    m, state, out = len(step.X0), step.state, KernelContact(len(step.X0))
    kernel.compiled.evaluate(
        m, len(disc.z0), contact.k_normal, contact.r_normal, contact.k_tangential, contact.r_tangential,
        contact.mu_static, contact.mu_kinetic, radius, step.velocity_gain,
        (step.X0, step.X_prev, step.velocity_offset, step.area, state.elongation, step.pose_prev, state.active,
         state.sliding, disc.pose0, disc.twist0, disc.P, disc.T, modes.touching, modes.sticking, modes.slip_sign,
         modes.slip_mu, np.ascontiguousarray(u, float), np.asarray(z, float), *out.outputs(),
         *out.derivative_outputs()))
    return out.result(contact.mu_kinetic, derivatives=derivatives, disc=derivatives and len(disc.z0) > 0)


def _evaluate_numpy(contact, radius, step: SurfaceStep, disc: DiscUnknowns, u, z, modes, derivatives: bool):
    gain = step.velocity_gain
    nodes = NodeMotion(step.X0 + u, gain * u + step.velocity_offset, step.X_prev, step.area)
    return evaluate_contact(contact, radius, nodes, DiscMotion(disc.pose(z), disc.twist(z), step.pose_prev),
                            step.state, modes=modes, derivatives=derivatives,
                            disc_derivatives=derivatives and len(disc.z0) > 0)


def _disc_rows(disc: DiscUnknowns, z, res: ContactResult, d_u, d_z, dofs):
    """The disc equations' residual (k,) and their Jacobian rows over the node DOFs ``dofs`` and z."""
    dW_du, dW_dz = res.wrench_jacobians(d_u, d_z, disc.P)
    law = disc.law
    return law.residual(z, res.wrench), law.B @ dW_du[:, dofs], law.A + law.B @ dW_dz


def _times_blocks(g: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """G D for a block-diagonal D of 2 x 2 ``blocks`` (n, 2, 2): (G D)[:, 2j + b] = sum_a G[:, 2j + a] D[j, a, b]."""
    g3 = g.reshape(g.shape[0], g.shape[1] // 2, 2)
    out = np.empty_like(g3)
    for col in range(2):
        np.multiply(g3[:, :, 0], blocks[:, 0, col], out=out[:, :, col])
        out[:, :, col] += g3[:, :, 1] * blocks[:, 1, col]
    return out.reshape(g.shape)


def _lu_solve(linear: _Linear, rhs: np.ndarray) -> np.ndarray:
    x, info = lapack.dgetrs(linear.lu, linear.piv, rhs)
    return x


def _filled(m: int, value: float) -> np.ndarray:
    """An (m,) array of ``value`` (np.full, without its Python-level overhead)."""
    out = np.empty(m)
    out.fill(value)
    return out


def _pair(nodes: np.ndarray) -> np.ndarray:
    """The (x, y) DOF indices 2 i, 2 i + 1 of nodes i, interleaved."""
    return (2 * np.asarray(nodes, int)[:, None] + np.arange(2)).ravel()
