"""The penalty contact interface of Fig. 3, eqs. (3)-(11), vectorised over candidate top nodes.

For each top node S_i at deformed position X_i, with r_i = X_i - c from the disc centre c:
  n_i = r_i / |r_i| (outward from the disc), t_i = z x n_i, penetration delta_i = R - |r_i|  (eq. 4).
The disc point P_i coinciding with S_i moves at v_P = v_c + omega z x r_i (eq. 1); w_i = v_P - V_i is the
relative velocity of eq. (3) and Delta w_i its increment over the step.
  Normal (K28, R29):     F_N = max(0, k_n delta + r_n delta_dot), delta_dot = n . w, only while delta > 0 (eq. 5).
  Tangential (K23, R24): trial F_t = k_t (s_prev + t . Delta w) + r_t (t . w), s = spring elongation, zero when
                         the node comes into contact (eq. 6).
  Friction:              stick while |F_t| <= mu F_N, with mu = mu_s from stick and mu_k from slip; otherwise slip
                         at F_t = mu_k F_N sign(trial). While slipping the tangential spring is held at the slip
                         limit (s = F_t / k_t), so that sticking resumes without a jump in force.
The force on node S_i is f_i = F_N n_i + F_t t_i (eqs. 7-8); the disc receives -f_i at P_i (eq. 9), giving the
resultant force and moment about its centre, eqs. (10)-(11).

The result carries the derivatives of the node forces and of the disc wrench with respect to the node
positions X and velocities V and to the disc pose (x, y, theta) and twist (v_x, v_y, omega), so that the same
code serves a layer stepper (disc motion given) and a monolithic solver (disc motion unknown).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parameters import ContactParameters

__all__ = ["ContactState", "ContactResult", "evaluate_contact"]

_J = np.array([[0.0, -1.0], [1.0, 0.0]])   # z x (.) in the plane


@dataclass
class ContactState:
    """Per top node history of the interface: in contact, slipping, tangential spring elongation s [m]."""

    active: np.ndarray
    sliding: np.ndarray
    elongation: np.ndarray

    @classmethod
    def empty(cls, n: int) -> "ContactState":
        return cls(np.zeros(n, bool), np.zeros(n, bool), np.zeros(n))

    def copy(self) -> "ContactState":
        return ContactState(self.active.copy(), self.sliding.copy(), self.elongation.copy())

    def take(self, idx) -> "ContactState":
        return ContactState(self.active[idx], self.sliding[idx], self.elongation[idx])

    def put(self, idx, other: "ContactState") -> None:
        self.active[idx], self.sliding[idx], self.elongation[idx] = other.active, other.sliding, other.elongation


@dataclass
class ContactResult:
    """Interface forces for m candidate nodes and their derivatives.

    force : (m, 2) force on each node [N]; normal, tangential : (m,) F_N and F_t [N]; penetration (m,) [m];
    state : the updated ContactState; wrench : (3,) (F_x [N], F_y [N], tau [N m]) on the disc about its centre;
    spring_energy : potential energy of the penalty springs [J];
    dfdX, dfdV : (m, 2, 2) d force_i / d X_i [N/m], d V_i [N s/m]; dfdpose, dfdtwist : (m, 2, 3);
    dWdX, dWdV : (m, 3, 2) d wrench / d X_i, d V_i; dWdpose, dWdtwist : (3, 3).
    """

    force: np.ndarray
    normal: np.ndarray
    tangential: np.ndarray
    penetration: np.ndarray
    state: ContactState
    wrench: np.ndarray
    spring_energy: float
    dfdX: np.ndarray
    dfdV: np.ndarray
    dfdpose: np.ndarray
    dfdtwist: np.ndarray
    dWdX: np.ndarray
    dWdV: np.ndarray
    dWdpose: np.ndarray
    dWdtwist: np.ndarray


def _outer(a, b):
    return a[:, :, None] * b[:, None, :]


def evaluate_contact(params: ContactParameters, radius: float, X: np.ndarray, V: np.ndarray, X_prev: np.ndarray,
                     pose, twist, pose_prev, previous: ContactState) -> ContactResult:
    """Evaluate the interface at the end of a step.

    Parameters
    ----------
    params : ContactParameters — penalty gains and friction coefficients
    radius : float — disc radius R [m]
    X, V : (m, 2) deformed positions [m] and velocities [m/s] of the candidate nodes at the step end
    X_prev : (m, 2) their positions at the step start [m] (for the tangential spring increment)
    pose, pose_prev : (x [m], y [m], theta [rad]) of the disc at the step end and start
    twist : (v_x [m/s], v_y [m/s], omega [rad/s]) of the disc at the step end
    previous : ContactState of these nodes at the step start
    """
    p = params
    pose, twist, pose_prev = (np.asarray(a, float) for a in (pose, twist, pose_prev))
    c, theta = pose[:2], pose[2]
    v_c, omega = twist[:2], twist[2]
    r = X - c
    dist = np.hypot(r[:, 0], r[:, 1])
    n = r / dist[:, None]
    t = n @ _J.T
    Jr = r @ _J.T
    penetration = radius - dist
    w = v_c + omega * Jr - V
    dw_inc = (c - pose_prev[:2]) + (theta - pose_prev[2]) * Jr - (X - X_prev)
    rate = np.einsum("ij,ij->i", n, w)          # delta_dot [m/s]
    v_t = np.einsum("ij,ij->i", t, w)
    slip_inc = np.einsum("ij,ij->i", t, dw_inc)

    touching = penetration > 0.0
    f_n = np.where(touching, np.maximum(p.k_normal * penetration + p.r_normal * rate, 0.0), 0.0)
    pushing = f_n > 0.0
    s0 = np.where(previous.active, previous.elongation, 0.0)
    f_trial = p.k_tangential * (s0 + slip_inc) + p.r_tangential * v_t
    limit = np.where(previous.sliding & previous.active, p.mu_kinetic, p.mu_static) * f_n
    stick = np.abs(f_trial) <= limit
    sign = np.sign(f_trial)
    f_t = np.where(touching, np.where(stick, f_trial, p.mu_kinetic * f_n * sign), 0.0)
    elongation = np.where(touching, np.where(stick, s0 + slip_inc, f_t / p.k_tangential), 0.0)
    state = ContactState(touching.copy(), touching & ~stick, elongation)
    force = f_n[:, None] * n + f_t[:, None] * t

    # partial derivatives per node: wrt r (w, Delta w held), w and Delta w
    inv_d = 1.0 / dist
    gn_r = (-p.k_normal * n + (p.r_normal * v_t * inv_d)[:, None] * t) * pushing[:, None]
    gn_w = p.r_normal * n * pushing[:, None]
    gt_r_stick = (-(p.k_tangential * np.einsum("ij,ij->i", n, dw_inc) + p.r_tangential * rate) * inv_d)[:, None] * t
    slip_gain = (p.mu_kinetic * sign)[:, None]
    st = (stick & touching)[:, None]
    sl = (~stick & touching)[:, None]
    gt_r = np.where(st, gt_r_stick, 0.0) + np.where(sl, slip_gain * gn_r, 0.0)
    gt_w = np.where(st, p.r_tangential * t, 0.0) + np.where(sl, slip_gain * gn_w, 0.0)
    gt_dw = np.where(st, p.k_tangential * t, 0.0)
    df_dr = (_outer(n, gn_r) + _outer(t, gt_r)
             + (f_n * inv_d)[:, None, None] * _outer(t, t) - (f_t * inv_d)[:, None, None] * _outer(n, t))
    df_dw = _outer(n, gn_w) + _outer(t, gt_w)
    df_ddw = _outer(t, gt_dw)

    d_theta = theta - pose_prev[2]
    dfdX = df_dr + omega * df_dw @ _J + df_ddw @ (d_theta * _J - np.eye(2))
    dfdV = -df_dw
    dfdpose = np.concatenate([-dfdX, np.einsum("mij,mj->mi", df_ddw, Jr)[:, :, None]], axis=2)
    dfdtwist = np.concatenate([df_dw, np.einsum("mij,mj->mi", df_dw, Jr)[:, :, None]], axis=2)

    # the disc receives -f_i at r_i: wrench_i = -(f_x, f_y, r x f)
    moment = Jr[:, 0] * force[:, 0] + Jr[:, 1] * force[:, 1]          # r x f
    wrench = -np.array([force[:, 0].sum(), force[:, 1].sum(), moment.sum()])
    arm_grad = np.column_stack([force[:, 1], -force[:, 0]])            # d(r x f)/dr at fixed f
    dmdX = arm_grad + np.einsum("mi,mij->mj", Jr, dfdX)
    dWdX = -np.concatenate([dfdX, dmdX[:, None, :]], axis=1)
    dWdV = -np.concatenate([dfdV, np.einsum("mi,mij->mj", Jr, dfdV)[:, None, :]], axis=1)
    dmdpose = np.einsum("mi,mij->mj", Jr, dfdpose)
    dmdpose[:, :2] -= arm_grad
    dWdpose = -np.concatenate([dfdpose.sum(axis=0), dmdpose.sum(axis=0)[None, :]], axis=0)
    dWdtwist = -np.concatenate([dfdtwist.sum(axis=0),
                                np.einsum("mi,mij->j", Jr, dfdtwist)[None, :]], axis=0)

    energy = 0.5 * p.k_normal * np.sum(np.where(touching, penetration, 0.0) ** 2) \
        + 0.5 * p.k_tangential * np.sum(elongation**2)
    return ContactResult(force, f_n, f_t, np.where(touching, penetration, 0.0), state, wrench, float(energy),
                         dfdX, dfdV, dfdpose, dfdtwist, dWdX, dWdV, dWdpose, dWdtwist)
