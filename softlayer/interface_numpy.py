"""The contact interface's solver in numpy: the specification that the compiled kernel (``softlayer/_kernel.c``)
is held to, and the path that takes every case the kernel leaves (``softlayer.kernel``).

An active-set method (``solve_interface_numpy``): Newton's method with each node's contact and friction modes
frozen (``newton_numpy``), the modes then updated from the laws, releases predicted ahead of the laws
(``predict_release``). Its Newton solves and law evaluations run compiled where the kernel is built
(``_newton``, ``_evaluate``), so that the kernel's pieces are tested inside the numpy rounds too.
Units: m, m/s, rad, N; G [m/N].
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from scipy.linalg import lapack

from . import kernel
from .contact import ContactModes, ContactResult, DiscMotion, NodeMotion, evaluate_contact
from .interface_types import (ConvergenceError, DiscUnknowns, InterfaceSolution, NewtonMatrix, NewtonSolve,
                              SurfaceStep, filled)
from .parameters import ContactParameters

__all__ = ["changed_modes", "evaluate_numpy", "newton_numpy", "predict_release", "solve_interface_numpy",
           "start_modes"]


def _newton(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, u, z, modes: ContactModes, tol,
            max_iter) -> NewtonSolve:
    """Newton's method with the modes frozen: the compiled kernel's (``kernel.newton``) where it is built, else
    ``newton_numpy``, its specification; both give the same iterates to round-off."""
    if kernel.compiled is None:
        return newton_numpy(contact, radius, compliance, step, disc, u, z, modes, tol, max_iter)
    return kernel.newton(contact, radius, compliance, step, disc, u, z, modes, tol, max_iter)


def _evaluate(contact, radius, step: SurfaceStep, disc: DiscUnknowns, u, z, modes, derivatives: bool):
    """The interface at (u, z) under ``modes``: ``kernel.evaluate`` where it is built, else ``evaluate_numpy``,
    the same law (``evaluate_contact``)."""
    if kernel.compiled is None:
        return evaluate_numpy(contact, radius, step, disc, u, z, modes, derivatives)
    return kernel.evaluate(contact, radius, step, disc, u, z, modes, derivatives)


def start_modes(contact: ContactParameters, radius: float, step: SurfaceStep, disc: DiscUnknowns, u, z):
    """The frozen modes of the first round: those of the step start (they rarely change within a step), plus the
    nodes that penetrate at the initial guess u, z, which start sticking."""
    state = step.state
    offset = step.X0 + u - disc.pose(z)[:2]
    touching = state.active | ((offset * offset).sum(axis=1) < radius * radius)
    was_sliding = state.active & state.sliding
    return ContactModes(touching, touching & ~was_sliding, np.where(was_sliding, np.sign(state.elongation), 0.0),
                        filled(len(step.X0), contact.mu_kinetic))


def solve_interface_numpy(contact: ContactParameters, radius: float, compliance: np.ndarray, step: SurfaceStep,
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
    costs a few back-substitutions, see ``predict_release``). A contact set that starts too wide by any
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
    modes = start_modes(contact, radius, step, disc, u, z)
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
            speculative = predict_release(*args, newton, modes, release)
            natural.touching[speculative] = natural.sticking[speculative] = False
        modes = natural
    raise ConvergenceError(f"contact interface did not converge ({iterations} Newton iterations in {rounds} "
                           f"active-set rounds, {m} candidate nodes, {int(res.state.active.sum())} in contact)")


def changed_modes(natural: ContactModes, modes: ContactModes) -> np.ndarray:
    """The nodes whose contact, stick or slip direction by the laws (``natural``) differ from the frozen ``modes``."""
    slipping = natural.touching & ~natural.sticking
    return ((natural.touching != modes.touching) | (natural.sticking != modes.sticking)
            | (slipping & (natural.slip_sign != modes.slip_sign)))


def newton_numpy(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, u, z, modes: ContactModes,
                  tol, max_iter) -> NewtonSolve:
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
        res = evaluate_numpy(contact, radius, step, disc, u, z, modes, derivatives=not final)
        if final:
            return NewtonSolve(u, z, res, True, iteration, linear, changed_modes(res.natural, modes))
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
            linear = NewtonMatrix(lu, piv, nt, z_rows, z_cols)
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
    return NewtonSolve(u, z, res, False, max_iter, linear, np.zeros(m, bool))


def predict_release(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, newton: NewtonSolve,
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


def evaluate_numpy(contact, radius, step: SurfaceStep, disc: DiscUnknowns, u, z, modes, derivatives: bool):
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


def _lu_solve(linear: NewtonMatrix, rhs: np.ndarray) -> np.ndarray:
    x, info = lapack.dgetrs(linear.lu, linear.piv, rhs)
    return x


def _pair(nodes: np.ndarray) -> np.ndarray:
    """The (x, y) DOF indices 2 i, 2 i + 1 of nodes i, interleaved."""
    return (2 * np.asarray(nodes, int)[:, None] + np.arange(2)).ravel()
