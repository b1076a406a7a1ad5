"""Case 2 as a first-order ODE for scipy's ``solve_ivp``: the opponent of the monolithic reference.

State y = (u, v, q, qd, s): layer displacement u [m] and velocity v [m/s] on the free DOFs, disc pose
q = (x [m], y [m], theta [rad]) and twist qd, tangential spring elongation s [m] of every top node.

  u' = v                       M v' = -K u - C v + E f(u, v, q, qd, s)
  q' = qd                      M_d qd' = wrench + (0, -m g, 0) + (F_c, 0, 0),  F_c = K39 (x_d - x) + R40 (v_d - v_x)
  s_i' = v_t,i                 sticking node
  s_i' = sign_i mu_k k_n delta_dot_i / k_t    slipping node: s stays at the slip limit mu_k F_N / k_t
  s_i' = 0                     node out of contact

k_n, r_n, k_t, r_t are node i's penalty gains: the per-area law of ``ContactParameters`` over its tributary area.
The forces come from ``softlayer.evaluate_contact`` itself, evaluated with no increment over the step
(X_prev = X, pose_prev = pose), so the tangential trial force is k_t s + r_t v_t.  The contact modes
(touching; sticking or slipping; slip direction) are discrete states, as in ``softlayer.contact``: they are
held over a segment of ``solve_ivp`` and switched at terminal events, then the integration restarts.
  entry        not touching -> touching (sticking, s = 0) when min(k_n delta, F_N,lin) rises through 0
  exit         touching -> not touching when min(k_n delta, F_N,lin) falls through 0
  breakaway    stick -> slip when |k_t s + r_t v_t| rises through mu_s F_N; s := sign mu_k F_N / k_t
  re-stick     slip -> stick when sign v_t falls through mu_k (k_n delta_dot) / k_t, the rate of the slip
               limit (the continuous form of the stick test of ``softlayer.contact``; r_n delta_ddot is dropped
               from dF_N/dt, r_n / k_n = 5e-7 s); s := sign mu_k F_N / k_t
As its step goes to 0 the implicit reference converges to the solution of this ODE (its laws are the
step-wise form of these; benchmarks/bench_reference.py measures the two against each other).

The explicit form has a dense Jacobian (M^-1 K for a consistent mass matrix).  ``jac_scaled`` returns
S J with S = diag(I, M, I, M_d, I), which is sparse; ``MassMatrixBDF`` is scipy's BDF with the Newton matrix
S - c S J factorised instead of I - c J (the same Newton iterates, hence the same solution).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.integrate import BDF, solve_ivp

from softroll.softlayer import (ContactModes, ContactState, DiscMotion, LayerModel, NodeMotion, evaluate_contact,
                       solve_static)
from softroll.softlayer.contact import node_gains
from softroll.scenarios import RollConfig

__all__ = ["IvpRollModel", "IvpResult", "MassMatrixBDF", "integrate"]


class MassMatrixBDF(BDF):
    """scipy's BDF for y' = f(y) whose ``jac`` returns S J (S: sparse, invertible ``scaling``).

    Newton's system (I - c J) dy = b is solved as (S - c S J) dy = S b: the same iterates as the plain BDF
    with the Jacobian J, with a sparse factorisation where I - c J is dense.
    """

    def __init__(self, fun, t0, y0, t_bound, scaling=None, **options):
        super().__init__(fun, t0, y0, t_bound, **options)
        if scaling is None or not sp.issparse(self.J):
            raise ValueError("MassMatrixBDF needs scaling (sparse S) and a jac that returns sparse S J")
        S = sp.csc_matrix(scaling)
        shift = (S - sp.eye(self.n, format="csc")).tocsc()

        def lu(A):
            self.nlu += 1
            return spla.splu((A + shift).tocsc())

        self.lu = lu
        self.solve_lu = lambda LU, b: LU.solve(S @ b)


@dataclass
class IvpResult:
    """Samples at ``t`` [s] of x [m] and sinkage [m]; wall time [s]; solve_ivp segments, contact mode
    switches (``events``) and scipy's counts of RHS calls, Jacobians and LU factorisations."""

    t: np.ndarray
    x: np.ndarray
    sinkage: np.ndarray
    wall_s: float
    segments: int
    events: int
    nfev: int
    njev: int
    nlu: int


class IvpRollModel:
    """The Case 2 system of ``config`` as an ODE with frozen contact modes (see the module docstring).

    Modes: ``active``, ``sliding`` (n_top,) bool and ``sign`` (n_top,) slip direction of each top node.
    """

    guard = 5e-3          # a segment ends when the disc has moved this far [m] (the event window moves)

    def __init__(self, config: RollConfig = RollConfig()):
        self.config = config
        self.model = m = LayerModel(config.layer)
        self.contact = config.contact
        self.radius = config.disc.radius
        self.controller = config.controller()
        self.n, self.n_top = m.n_free, m.n_top
        n = self.n
        self.iq, self.iqd, self.i_s = 2 * n, 2 * n + 3, 2 * n + 6     # offsets of q, qd, s in y (u: 0, v: n)
        self.size = 2 * n + 6 + self.n_top
        self.top = m.top_dofs                                    # (n_top, 2) free-vector indices
        self.X0 = m.top_positions
        # the penalty gains of each top node [N/m, N s/m]: the per-area law over its tributary area
        self.k_n, self.r_n, self.k_t, self.r_t = node_gains(config.contact, m.top_area)
        self.mass_solve = _banded_cholesky(m.mass)
        d = config.disc
        self.disc_mass = np.array([d.mass, d.mass, d.inertia])
        self.gravity = np.array([0.0, -d.weight, 0.0])
        self.active = np.zeros(self.n_top, bool)
        self.sliding = np.zeros(self.n_top, bool)
        self.sign = np.zeros(self.n_top)
        self._base = self._constant_jacobian()
        self._dense = None

    # -- state ---------------------------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        """Static equilibrium at x0 (the same as ``MonolithicReference.start_at_equilibrium``); sets the modes."""
        c = self.config
        sol = solve_static(self.model, self.contact, self.radius, c.x0, c.disc.weight)
        y = np.zeros(self.size)
        y[:self.n] = sol.u
        y[self.iq:self.iq + 3] = sol.pose
        self.active = sol.state.active.copy()
        self.sliding = sol.state.active & sol.state.sliding
        self.sign = np.where(self.sliding, np.sign(sol.state.elongation), 0.0)
        y[self.i_s:] = np.where(self.active, sol.state.elongation, 0.0)
        return y

    def split(self, y):
        """Views (u, v, q, qd, s) of the state y."""
        n = self.n
        return y[:n], y[n:2 * n], y[2 * n:2 * n + 3], y[2 * n + 3:2 * n + 6], y[2 * n + 6:]

    def scaling(self) -> sp.csc_matrix:
        """S = diag(I, M, I, M_d, I): the mass of each block of equations."""
        n = self.n
        return sp.block_diag([sp.eye(n), self.model.mass, sp.eye(3), sp.diags(self.disc_mass),
                              sp.eye(self.n_top)], format="csc")

    # -- contact -------------------------------------------------------------------------------------
    def _kinematics(self, y, idx):
        """Geometry and relative motion of the top nodes idx: r = X - c [m], |r|, n, t, penetration [m],
        delta_dot = n.w and v_t = t.w [m/s]."""
        u, v, q, qd, _ = self.split(y)
        X = self.X0[idx] + u[self.top[idx]]
        V = v[self.top[idx]]
        r = X - q[:2]
        d = np.hypot(r[:, 0], r[:, 1])
        nrm = r / d[:, None]
        tan = np.column_stack([-nrm[:, 1], nrm[:, 0]])
        w = qd[:2] + qd[2] * np.column_stack([-r[:, 1], r[:, 0]]) - V
        rate = np.einsum("ij,ij->i", nrm, w)
        vt = np.einsum("ij,ij->i", tan, w)
        return X, V, r, d, nrm, tan, self.radius - d, rate, vt

    def _forces(self, y, derivatives: bool):
        """``evaluate_contact`` on the touching nodes with the modes frozen and no step increment."""
        idx = np.flatnonzero(self.active)
        u, v, q, qd, s = self.split(y)
        X = self.X0[idx] + u[self.top[idx]]
        V = v[self.top[idx]]
        ones = np.ones(idx.size, bool)
        slide = self.sliding[idx]
        previous = ContactState(ones, slide, s[idx])
        modes = ContactModes(ones, ~slide, self.sign[idx] * slide, np.full(idx.size, self.contact.mu_kinetic))
        res = evaluate_contact(self.contact, self.radius, NodeMotion(X, V, X, self.model.top_area[idx]),
                               DiscMotion(q, qd, q), previous, modes=modes, derivatives=derivatives)
        return idx, res

    # -- right-hand side -----------------------------------------------------------------------------
    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt at time t [s] with the current contact modes."""
        m, c = self.model, self.contact
        u, v, q, qd, s = self.split(y)
        idx, res = self._forces(y, derivatives=False)
        load = -(m.stiffness @ u) - m.damping @ v
        load[self.top[idx].ravel()] += res.force.ravel()
        x_d, v_d = self._desired(t)
        kp, kd = self.config.kp, self.config.kd
        disc = res.wrench + self.gravity
        disc[0] += kp * (x_d - q[0]) + kd * (v_d - qd[0])
        sdot = np.zeros(self.n_top)
        if idx.size:
            rate, vt = self._kinematics(y, idx)[7:]
            slide = self.sliding[idx]
            sdot[idx] = np.where(slide, self.sign[idx] * c.mu_kinetic * self.k_n[idx] * rate / self.k_t[idx], vt)
        return np.concatenate([v, self.mass_solve(load), qd, disc / self.disc_mass, sdot])

    def _desired(self, t):
        """(x_d [m], v_d [m/s]) of the rest-to-rest trajectory at t [s]."""
        traj = self.controller.trajectory
        return float(traj.position(t)), float(traj.velocity(t))

    # -- Jacobian ------------------------------------------------------------------------------------
    def _constant_jacobian(self) -> sp.csr_matrix:
        """S J without the contact: u' = v, M v' = -K u - C v, q' = qd, PD on x."""
        m, n = self.model, self.n
        N = self.size
        z = sp.csr_matrix
        rows = [sp.hstack([z((n, n)), sp.eye(n), z((n, N - 2 * n))]),
                sp.hstack([-m.stiffness, -m.damping, z((n, N - 2 * n))]),
                sp.hstack([z((3, 2 * n + 3)), sp.eye(3), z((3, self.n_top))]),
                z((3, N)), z((self.n_top, N))]
        base = sp.vstack(rows).tolil()
        base[self.iqd, self.iq] = -self.config.kp
        base[self.iqd, self.iqd] = -self.config.kd
        return base.tocsr()

    def _contact_jacobian(self, y) -> sp.csr_matrix:
        """The contact part of S J (rows of M v', M_d qd' and s')."""
        c, n = self.contact, self.n
        idx, res = self._forces(y, derivatives=True)
        N = self.size
        if idx.size == 0:
            return sp.csr_matrix((N, N))
        X, V, r, d, nrm, tan, _, rate, vt = self._kinematics(y, idx)
        slide = self.sliding[idx]
        stick = (~slide).astype(float)
        k = idx.size
        # node force f_i: remove the step-increment terms of evaluate_contact (d f / d Delta w = t k_t t^T)
        k_t = self.k_t[idx]
        inc = (k_t * stick)[:, None, None] * tan[:, :, None] * tan[:, None, :]
        fX = res.dfdX + inc                                              # (k, 2, 2)
        fV = res.dfdV
        fc = np.concatenate([-fX, np.zeros((k, 2, 1))], axis=2)          # d f / d pose (no theta dependence)
        ftw = res.force_jacobian(np.zeros((3, 3)), np.eye(3))            # (k, 2, 3): z = twist
        fs = (k_t * stick)[:, None] * tan                                # (k, 2)
        f = res.force

        def moment(A):      # d(r x f)/d(.) from d f/d(.) at r held: r_x A_y - r_y A_x
            return r[:, 0, None] * A[:, 1] - r[:, 1, None] * A[:, 0]

        geo = np.column_stack([f[:, 1], -f[:, 0]])                       # d(r x f)/dr at f held
        wX = -np.concatenate([fX, (moment(fX) + geo)[:, None]], axis=1)  # (k, 3, 2) wrench wrt X_i
        wV = -np.concatenate([fV, moment(fV)[:, None]], axis=1)
        ws = -np.column_stack([fs, moment(fs[:, :, None])[:, 0]])        # (k, 3)
        geo_c = np.concatenate([-geo, np.zeros((k, 1))], axis=1)
        wc = -np.concatenate([fc.sum(0), (moment(fc) + geo_c).sum(0)[None]], axis=0)   # (3, 3)
        wtw = -np.concatenate([ftw.sum(0), moment(ftw).sum(0)[None]], axis=0)
        # s' rows: v_t (stick) or sign mu_k k_n delta_dot / k_t (slip)
        omega = y[self.iqd + 2]
        gain = (self.sign[idx] * c.mu_kinetic * self.k_n[idx] / k_t)[:, None]
        sX = np.where(slide[:, None], gain * (vt[:, None] * tan / d[:, None] - omega * tan),
                      -rate[:, None] * tan / d[:, None] + omega * nrm)
        sV = np.where(slide[:, None], -gain * nrm, -tan)
        sc = np.column_stack([-sX, np.zeros(k)])
        stw = np.column_stack([np.where(slide[:, None], gain * nrm, tan), np.where(slide, 0.0, d)])

        tops = self.top[idx]                                             # (k, 2)
        ucol, vcol = tops, n + tops
        qcol, qdcol = self.iq + np.arange(3), self.iqd + np.arange(3)
        scol = self.i_s + idx
        R, C, D = [], [], []

        def put(rows, cols, vals):
            rr, cc = np.broadcast_arrays(rows, cols)
            R.append(rr.ravel()), C.append(cc.ravel()), D.append(np.broadcast_to(vals, rr.shape).ravel())

        vrow = (n + tops)[:, :, None]
        put(vrow, ucol[:, None, :], fX)
        put(vrow, vcol[:, None, :], fV)
        put(vrow, qcol[None, None, :], fc)
        put(vrow, qdcol[None, None, :], ftw)
        put(vrow[:, :, 0], scol[:, None], fs)
        drow = qdcol[None, :, None]
        put(drow, ucol[:, None, :], wX)
        put(drow, vcol[:, None, :], wV)
        put(drow[:, :, 0], scol[:, None], ws)
        put(qdcol[:, None], qcol[None, :], wc)
        put(qdcol[:, None], qdcol[None, :], wtw)
        srow = scol[:, None]
        put(srow, ucol, sX)
        put(srow, vcol, sV)
        put(srow, qcol[None, :], sc)
        put(srow, qdcol[None, :], stw)
        return sp.csr_matrix((np.concatenate(D), (np.concatenate(R), np.concatenate(C))), shape=(N, N))

    def jac_scaled(self, t: float, y: np.ndarray) -> sp.csc_matrix:
        """S d(rhs)/dy, sparse (for ``MassMatrixBDF``)."""
        return (self._base + self._contact_jacobian(y)).tocsc()

    def jac_dense(self, t: float, y: np.ndarray) -> np.ndarray:
        """d(rhs)/dy as a dense array (for scipy's plain BDF): M^-1 K, M^-1 C are dense."""
        n = self.n
        if self._dense is None:
            base = self._base.toarray()
            base[n:2 * n] = self.mass_solve(base[n:2 * n])
            base[self.iqd:self.iqd + 3] /= self.disc_mass[:, None]
            unit = np.zeros((n, 2 * self.n_top))
            unit[self.top.ravel(), np.arange(2 * self.n_top)] = 1.0
            self._dense = base, self.mass_solve(unit)              # M^-1 E on every top DOF
        base, minv_top = self._dense
        J = base.copy()
        Cj = self._contact_jacobian(y)
        rows = np.flatnonzero(np.diff(Cj.indptr))
        vrows = rows[(rows >= n) & (rows < 2 * n)]
        if vrows.size:
            pos = np.empty(n, int)
            pos[self.top.ravel()] = np.arange(2 * self.n_top)
            J[n:2 * n] += minv_top[:, pos[vrows - n]] @ Cj[vrows].toarray()
        other = rows[rows >= 2 * n]
        block = Cj[other].toarray()
        dq = (other >= self.iqd) & (other < self.iqd + 3)
        block[dq] /= self.disc_mass[other[dq] - self.iqd][:, None]
        J[other] += block
        return J

    # -- events and mode switches --------------------------------------------------------------------
    def event_values(self, y, idx):
        """Event functions of the nodes idx under their current modes, and the trial forces.

        gap = min(k_n delta, F_N,lin) [N] (> 0: the contact law says touching, F_N,lin = k_n delta + r_n delta_dot);
        friction: sticking node mu_s F_N,lin - |k_t s + r_t v_t| [N] (> 0: sticks); slipping node
        k_t sign v_t - mu_k k_n delta_dot [N/s] (> 0: the free spring would outrun the slip limit, keeps
        slipping); nan out of contact. Returns (gap, friction, trial force [N], F_N,lin [N]).
        """
        c = self.contact
        k_n, r_n, k_t, r_t = self.k_n[idx], self.r_n[idx], self.k_t[idx], self.r_t[idx]
        _, _, _, _, _, _, pen, rate, vt = self._kinematics(y, idx)
        f_lin = k_n * pen + r_n * rate
        gap = np.minimum(k_n * pen, f_lin)
        s = y[self.i_s + idx]
        trial = k_t * s + r_t * vt
        stick = c.mu_static * f_lin - np.abs(trial)
        slip = k_t * self.sign[idx] * vt - c.mu_kinetic * k_n * rate
        friction = np.where(self.sliding[idx], slip, stick)
        friction[~self.active[idx]] = np.nan
        return gap, friction, trial, f_lin

    def events(self, y):
        """Terminal event functions for one segment: gap and friction of the nodes near the disc, and the
        guard on the disc's travel. Returns (events, labels) with labels (node, "gap" | "friction" | "guard")."""
        x0 = y[self.iq]
        u = y[:self.n]
        pos = self.X0 + u[self.top]
        near = np.flatnonzero(np.hypot(pos[:, 0] - x0, pos[:, 1] - y[self.iq + 1]) < self.radius + self.guard + 1e-3)
        near = np.union1d(near, np.flatnonzero(self.active))
        cache = {}

        def values(t, yy):        # solve_ivp calls every event with the same (t, y) objects
            if cache.get("y") is not yy or cache["t"] != t:
                cache.update(t=t, y=yy, v=self.event_values(yy, near)[:2])
            return cache["v"]

        evs, labels = [], []
        for j, node in enumerate(near):
            def gap(t, yy, j=j):
                return values(t, yy)[0][j]
            gap.terminal, gap.direction = True, (-1.0 if self.active[node] else 1.0)
            evs.append(gap), labels.append((node, "gap"))
            if self.active[node]:
                def fric(t, yy, j=j):
                    return values(t, yy)[1][j]
                fric.terminal, fric.direction = True, -1.0
                evs.append(fric), labels.append((node, "friction"))

        def guard(t, yy):
            return abs(yy[self.iq] - x0) - self.guard
        guard.terminal, guard.direction = True, 1.0
        evs.append(guard), labels.append((-1, "guard"))
        return evs, labels

    def switch(self, y, node: int, kind: str) -> np.ndarray:
        """Apply the mode change of ``node`` whose ``kind`` event fired; returns y with s projected."""
        c = self.contact
        y = y.copy()
        _, _, trial, f_lin = self.event_values(y, np.array([node]))
        if kind == "gap":
            if self.active[node]:                          # exit
                self.active[node] = self.sliding[node] = False
                self.sign[node] = 0.0
                y[self.i_s + node] = 0.0
            else:                                          # entry, sticking with s = 0
                self.active[node], self.sliding[node], self.sign[node] = True, False, 0.0
                y[self.i_s + node] = 0.0
                _, _, trial, f_lin = self.event_values(y, np.array([node]))
                if abs(trial[0]) > c.mu_static * f_lin[0]:
                    self._slip(y, node, trial[0], f_lin[0])
        elif kind == "friction":
            if self.sliding[node]:                         # re-stick at the slip limit
                y[self.i_s + node] = self.sign[node] * c.mu_kinetic * f_lin[0] / self.k_t[node]
                self.sliding[node], self.sign[node] = False, 0.0
            else:                                          # breakaway
                self._slip(y, node, trial[0], f_lin[0])
        return y

    def _slip(self, y, node, trial, f_lin):
        c = self.contact
        self.sliding[node], self.sign[node] = True, float(np.sign(trial))
        y[self.i_s + node] = self.sign[node] * c.mu_kinetic * f_lin / self.k_t[node]

    def consistent(self, y, tol: float = 1e-9) -> list:
        """Nodes whose current mode contradicts the laws at y by more than tol [N] (as (node, kind))."""
        idx = np.arange(self.n_top)
        gap, friction = self.event_values(y, idx)[:2]
        bad = [(i, "gap") for i in idx[self.active & (gap < -tol)]]
        bad += [(i, "gap") for i in idx[~self.active & (gap > tol)]]
        bad += [(i, "friction") for i in idx[self.active & (friction < -tol)]]
        return bad


def _banded_cholesky(matrix: sp.spmatrix):
    """Solver of the SPD banded ``matrix`` (the consistent mass: half-bandwidth 2 (ny + 2)) by LAPACK pbtrf."""
    coo = sp.coo_matrix(matrix)
    upper = coo.col >= coo.row
    band = int(np.max(coo.col[upper] - coo.row[upper]))
    ab = np.zeros((band + 1, matrix.shape[0]))
    ab[band + coo.row[upper] - coo.col[upper], coo.col[upper]] = coo.data[upper]
    factor = (la.cholesky_banded(ab, lower=False), False)
    return lambda rhs: la.cho_solve_banded(factor, rhs, check_finite=False)


# absolute tolerance per unit rtol of each block: u [m], v [m/s], q [m, m, rad], qd [m/s, m/s, rad/s], s [m]
ATOL_SCALES = {"u": 1e-3, "v": 1e-1, "q": 1e-2, "qd": 1e-1, "s": 1e-5}


def integrate(model: IvpRollModel, stop_time: float, rtol: float, dense: bool = False,
              t_eval: np.ndarray | None = None, max_segments: int = 20000) -> IvpResult:
    """Integrate from the static equilibrium to stop_time [s] with scipy's BDF, restarting at mode switches.

    rtol : relative tolerance; atol = rtol * ATOL_SCALES per block.
    dense : plain ``BDF`` with the dense Jacobian; else ``MassMatrixBDF`` with the sparse S J.
    t_eval : output times [s] (default: every 1 ms, from 0). The wall time counts the integration only, not the
    static equilibrium (as ``run_reference``).
    """
    n, nt = model.n, model.n_top
    sc = ATOL_SCALES
    atol = rtol * np.concatenate([np.full(n, sc["u"]), np.full(n, sc["v"]), np.full(3, sc["q"]),
                                  np.full(3, sc["qd"]), np.full(nt, sc["s"])])
    t_eval = np.linspace(0.0, stop_time, int(round(stop_time / 1e-3)) + 1) if t_eval is None else t_eval
    y = model.initial_state()
    if dense:
        model.jac_dense(0.0, y)                  # the dense M^-1 K, M^-1 C, M^-1 E: set-up, not timed
        solver = dict(method="BDF", jac=model.jac_dense)
    else:
        solver = dict(method=MassMatrixBDF, jac=model.jac_scaled, scaling=model.scaling())
    start = time.perf_counter()
    y = _settle(model, y)
    t, ts, xs, ys = 0.0, [t_eval[:1]], [y[model.iq:model.iq + 1]], [y[model.iq + 1:model.iq + 2]]
    stats = np.zeros(3, int)
    segments = switches = 0
    while t < stop_time:
        segments += 1
        if segments > max_segments:
            raise RuntimeError(f"more than {max_segments} segments by t = {t:.6g} s")
        evs, labels = model.events(y)
        te = t_eval[(t_eval > t) & (t_eval <= stop_time)]
        sol = solve_ivp(model.rhs, (t, stop_time), y, t_eval=te, events=evs, rtol=rtol, atol=atol, **solver)
        stats += (sol.nfev, sol.njev, sol.nlu)
        if len(sol.t):
            ts.append(sol.t), xs.append(sol.y[model.iq]), ys.append(sol.y[model.iq + 1])
        if sol.status < 0:
            raise RuntimeError(f"solve_ivp failed at t = {t:.6g} s: {sol.message}")
        if sol.status == 0:
            break
        t, i = min((sol.t_events[i][0], i) for i in range(len(evs)) if len(sol.t_events[i]))
        y = sol.y_events[i][0]
        node, kind = labels[i]
        if kind != "guard":
            switches += 1
            y = model.switch(y, node, kind)
        y = _settle(model, y)
    wall = time.perf_counter() - start
    t_all, x_all, y_all = (np.concatenate(a) for a in (ts, xs, ys))
    c = model.config
    return IvpResult(t_all, x_all, c.layer.thickness + c.disc.radius - y_all, wall, segments, switches, *stats)


def _settle(model: IvpRollModel, y: np.ndarray, rounds: int = 4) -> np.ndarray:
    """Switch the nodes whose mode the laws contradict at y (a switch can upset a neighbour at once)."""
    for _ in range(rounds):
        bad = model.consistent(y)
        if not bad:
            return y
        for node, kind in bad:
            y = model.switch(y, node, kind)
    raise RuntimeError(f"contact modes still inconsistent after {rounds} rounds: {model.consistent(y)}")
