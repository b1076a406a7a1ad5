"""The penalty contact interface of Fig. 3, eqs. (3)-(11), vectorised over candidate top nodes.

For each top node S_i at deformed position X_i, with r_i = X_i - c from the disc centre c:
  n_i = r_i / |r_i| (outward from the disc), t_i = z x n_i, penetration delta_i = R - |r_i|  (eq. 4).
The disc point P_i coinciding with S_i moves at v_P = v_c + omega z x r_i (eq. 1); w_i = v_P - V_i is the
relative velocity of eq. (3) and Delta w_i its increment over the step.
  Normal (K28, R29):     F_N = k_n delta + r_n delta_dot, delta_dot = n . w, while delta > 0 and F_N > 0 (eq. 5).
  Tangential (K23, R24): trial F_t = k_t (s_prev + t . Delta w) + r_t (t . w), s = spring elongation, zero when
                         the node comes into contact, so the step of first contact adds no elongation (eq. 6).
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
    dfdX, dfdV : (m, 2, 2) d force_i / d X_i [N/m], d V_i [N s/m];
    natural : (touching, sticking, slip sign, slip mu, |trial| within the friction bound) by the laws
    themselves, whatever was frozen.
    The derivatives with respect to the disc follow from three (m, 2) arrays, ``d_theta`` = d force_i / d theta,
    ``d_omega`` = d force_i / d omega and ``arm`` = z x r_i (the lever of node i): ``dfdpose``, ``dfdtwist``
    (m, 2, 3), ``dWdX``, ``dWdV`` (m, 3, 2), ``dWdpose`` and ``dWdtwist`` (3, 3) are built from them on demand.
    """

    force: np.ndarray
    normal: np.ndarray
    tangential: np.ndarray
    penetration: np.ndarray
    state: ContactState
    wrench: np.ndarray
    spring_energy: float
    dfdX: np.ndarray = None
    dfdV: np.ndarray = None
    natural: tuple = ()
    d_theta: np.ndarray = None
    d_omega: np.ndarray = None
    arm: np.ndarray = None

    @property
    def dfdpose(self) -> np.ndarray:
        return np.concatenate([-self.dfdX, self.d_theta[:, :, None]], axis=2)

    @property
    def dfdtwist(self) -> np.ndarray:
        return np.concatenate([-self.dfdV, self.d_omega[:, :, None]], axis=2)

    def _moment_rows(self, d: np.ndarray) -> np.ndarray:
        """d(r x f)/d(.) for per-node force derivatives d (m, 2, j), the lever held fixed."""
        return np.einsum("mi,mij->mj", self.arm, d)

    @property
    def dWdX(self) -> np.ndarray:
        lever = np.column_stack([self.force[:, 1], -self.force[:, 0]])       # d(r x f)/dr at fixed f
        return -np.concatenate([self.dfdX, (lever + self._moment_rows(self.dfdX))[:, None, :]], axis=1)

    @property
    def dWdV(self) -> np.ndarray:
        return -np.concatenate([self.dfdV, self._moment_rows(self.dfdV)[:, None, :]], axis=1)

    @property
    def dWdpose(self) -> np.ndarray:
        lever = np.column_stack([self.force[:, 1], -self.force[:, 0]])
        moment = self._moment_rows(self.dfdpose).sum(axis=0)
        moment[:2] -= lever.sum(axis=0)                                       # r = X - c
        return -np.vstack([self.dfdpose.sum(axis=0), moment])

    @property
    def dWdtwist(self) -> np.ndarray:
        return -np.vstack([self.dfdtwist.sum(axis=0), self._moment_rows(self.dfdtwist).sum(axis=0)])


def evaluate_contact(params: ContactParameters, radius: float, X: np.ndarray, V: np.ndarray, X_prev: np.ndarray,
                     pose, twist, pose_prev, previous: ContactState,
                     frozen: tuple | None = None,
                     derivatives: bool = True, disc_derivatives: bool = True) -> ContactResult:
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
    frozen : optional per-node modes (touching, sticking, slip sign, slip friction coefficient) that override
        detection and the friction test, so that each node keeps one smooth branch within a Newton solve
    derivatives : compute the Jacobians (else they are None)
    disc_derivatives : also those with respect to the disc pose and twist, and the wrench's (else None)
    """
    p = params
    cx, cy, theta = pose
    vcx, vcy, omega = twist
    rx, ry = X[:, 0] - cx, X[:, 1] - cy
    dist = np.sqrt(rx * rx + ry * ry)
    inv_d = 1.0 / dist
    nx, ny = rx * inv_d, ry * inv_d                 # n; t = z x n = (-ny, nx); z x r = (-ry, rx)
    penetration = radius - dist
    wx = vcx - omega * ry - V[:, 0]                 # w = v_c + omega z x r - V
    wy = vcy + omega * rx - V[:, 1]
    d_theta = theta - pose_prev[2]
    dwx = (cx - pose_prev[0]) - d_theta * ry - (X[:, 0] - X_prev[:, 0])
    dwy = (cy - pose_prev[1]) + d_theta * rx - (X[:, 1] - X_prev[:, 1])
    rate = nx * wx + ny * wy                        # delta_dot [m/s]
    v_t = nx * wy - ny * wx
    # the tangential spring is born relaxed when the node comes into contact: a node that was not in
    # contact at the step start counts no relative tangential motion in this step
    was_active = previous.active.astype(float)
    slip_inc = (nx * dwy - ny * dwx) * was_active

    f_lin = p.k_normal * penetration + p.r_normal * rate
    s0 = previous.elongation * previous.active
    f_trial = p.k_tangential * (s0 + slip_inc) + p.r_tangential * v_t
    was_sliding = previous.sliding & previous.active
    # in contact: inside the disc and the normal spring-damper in compression (eq. 5)
    nat_touch = (penetration > 0.0) & (f_lin > 0.0)
    mu = p.mu_static + (p.mu_kinetic - p.mu_static) * was_sliding
    within_bound = np.abs(f_trial) <= mu * np.maximum(f_lin, 0.0)
    nat_stick = nat_touch & within_bound
    nat_sign = np.sign(f_trial)
    nat_mu = np.full(len(X), p.mu_kinetic)
    touching, stick, sign, mu_slip = (nat_touch, nat_stick, nat_sign, nat_mu) if frozen is None else frozen
    stick = stick & touching
    slip = touching & ~stick
    tf, sf, lf = touching.astype(float), stick.astype(float), slip.astype(float)
    f_n = f_lin * tf
    f_t = f_trial * sf + mu_slip * f_n * sign * lf
    elongation = (s0 + slip_inc) * sf + f_t * (lf / p.k_tangential)
    state = ContactState(touching.copy(), slip, elongation)
    fx = f_n * nx - f_t * ny
    fy = f_n * ny + f_t * nx
    force = np.stack([fx, fy], axis=1)
    moment = rx * fy - ry * fx                     # r x f; the disc receives -f_i at r_i
    wrench = -np.array([fx.sum(), fy.sum(), moment.sum()])
    pen_in = penetration * tf
    energy = 0.5 * p.k_normal * float(pen_in @ pen_in) + 0.5 * p.k_tangential * float(elongation @ elongation)
    natural = (nat_touch, nat_stick, nat_sign, nat_mu, within_bound)
    if not derivatives:
        return ContactResult(force, f_n, f_t, pen_in, state, wrench, energy, natural=natural)

    # gradients of F_N and F_t wrt r (w, Delta w held), w and Delta w
    kr = p.r_normal * v_t * inv_d
    gnr_x, gnr_y = (-p.k_normal * nx - kr * ny) * tf, (-p.k_normal * ny + kr * nx) * tf
    gnw_x, gnw_y = p.r_normal * nx * tf, p.r_normal * ny * tf
    c_stick = -(p.k_tangential * (nx * dwx + ny * dwy) * was_active + p.r_tangential * rate) * inv_d * sf
    mu_s = mu_slip * sign * lf
    gtr_x, gtr_y = -c_stick * ny + mu_s * gnr_x, c_stick * nx + mu_s * gnr_y
    rt, kt = p.r_tangential * sf, p.k_tangential * sf
    gtw_x, gtw_y = -rt * ny + mu_s * gnw_x, rt * nx + mu_s * gnw_y
    gtd_x, gtd_y = -kt * ny * was_active, kt * nx * was_active
    a, b = f_n * inv_d, f_t * inv_d                 # geometric stiffness of the turning n and t
    # df/dr = n gn_r + t gt_r + a t t^T - b n t^T; df/dw = n gn_w + t gt_w; df/dDw = t gt_dw
    r00 = nx * gnr_x - ny * gtr_x + a * ny * ny + b * nx * ny
    r01 = nx * gnr_y - ny * gtr_y - (a * ny + b * nx) * nx
    r10 = ny * gnr_x + nx * gtr_x - (a * nx - b * ny) * ny
    r11 = ny * gnr_y + nx * gtr_y + a * nx * nx - b * ny * nx
    w00, w01 = nx * gnw_x - ny * gtw_x, nx * gnw_y - ny * gtw_y
    w10, w11 = ny * gnw_x + nx * gtw_x, ny * gnw_y + nx * gtw_y
    d00, d01, d10, d11 = -ny * gtd_x, -ny * gtd_y, nx * gtd_x, nx * gtd_y
    # chain rule: r = X - c, w = v_c + omega J r - V, Delta w = Delta c + Delta theta J r - Delta X;
    # (A J) = [A_01, -A_00; A_11, -A_10]
    x00 = r00 + omega * w01 + d_theta * d01 - d00
    x01 = r01 - omega * w00 - d_theta * d00 - d01
    x10 = r10 + omega * w11 + d_theta * d11 - d10
    x11 = r11 - omega * w10 - d_theta * d10 - d11
    m = len(X)
    dfdX = np.stack([x00, x01, x10, x11], axis=1).reshape(m, 2, 2)
    dfdV = -np.stack([w00, w01, w10, w11], axis=1).reshape(m, 2, 2)
    if not disc_derivatives:
        return ContactResult(force, f_n, f_t, pen_in, state, wrench, energy, dfdX, dfdV, natural)
    jrx, jry = -ry, rx                              # J r = z x r
    d_theta = np.stack([d00 * jrx + d01 * jry, d10 * jrx + d11 * jry], axis=1)
    d_omega = np.stack([w00 * jrx + w01 * jry, w10 * jrx + w11 * jry], axis=1)
    return ContactResult(force, f_n, f_t, pen_in, state, wrench, energy, dfdX, dfdV, natural, d_theta, d_omega,
                         np.stack([jrx, jry], axis=1))
