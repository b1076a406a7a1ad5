"""The penalty contact interface of Fig. 3, eqs. (3)-(11), vectorised over candidate top nodes.

The penalty gains are per unit contact area (``ContactParameters``, N/m^3 and N s/m^3); node S_i carries
them over its tributary area A_i [m^2], so that below k_n, r_n, k_t, r_t are the per-area gains times A_i
(``node_gains``, N/m and N s/m).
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

``relative_motion`` holds the kinematics (r, n, w, delta_dot, t . w). The result carries the derivatives of the
node forces with respect to the node positions X and velocities V, plus the compact terms from which
``force_jacobian`` and ``wrench_jacobians`` give those with respect to any affine parametrisation of the disc
pose (x, y, theta) and twist (v_x, v_y, omega), so that the same code serves a layer stepper (disc motion
given) and a monolithic solver (disc motion unknown).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np

from .parameters import ContactParameters

__all__ = ["ContactModes", "ContactResult", "ContactState", "DiscMotion", "NodeGains", "NodeMotion",
           "RelativeMotion", "evaluate_contact", "node_gains", "relative_motion"]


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


class ContactModes(NamedTuple):
    """The discrete branch of the contact law at each of m nodes, (m,) arrays.

    touching : bool, in contact (penetrating, normal spring-damper in compression, eq. 5)
    sticking : bool, the tangential spring-damper holds (|trial F_t| <= mu F_N); only where touching
    slip_sign : float, direction of the slip force along t (-1, 0 or +1); only where slipping
    slip_mu : float, friction coefficient of the slip force [-] (mu_k by the law; mu_s for a node that
        ``solve_interface`` holds at its static bound)
    """

    touching: np.ndarray
    sticking: np.ndarray
    slip_sign: np.ndarray
    slip_mu: np.ndarray


class NodeMotion(NamedTuple):
    """The m candidate nodes over a step: positions ``X`` (m, 2) [m] and velocities ``V`` (m, 2) [m/s] at
    the step end, positions ``X_prev`` (m, 2) [m] at the step start (for the tangential spring increment),
    and each node's tributary contact ``area`` (m,) [m^2] (``LayerModel.top_area``)."""

    X: np.ndarray
    V: np.ndarray
    X_prev: np.ndarray
    area: np.ndarray


class NodeGains(NamedTuple):
    """The penalty springs and dampers of m nodes, (m,) arrays: k_normal K28 [N/m], r_normal R29 [N s/m],
    k_tangential K23 [N/m], r_tangential R24 [N s/m]."""

    k_normal: np.ndarray
    r_normal: np.ndarray
    k_tangential: np.ndarray
    r_tangential: np.ndarray


def node_gains(params: ContactParameters, area) -> NodeGains:
    """Per-node gains of nodes with tributary ``area`` [m^2]: the per-area gains of ``params`` times the area."""
    area = np.asarray(area, float)
    return NodeGains(params.k_normal * area, params.r_normal * area, params.k_tangential * area,
                     params.r_tangential * area)


class DiscMotion(NamedTuple):
    """The disc over a step: ``pose`` (x [m], y [m], theta [rad]) and ``twist`` (v_x [m/s], v_y [m/s],
    omega [rad/s]) at the step end, ``pose_prev`` at the step start."""

    pose: np.ndarray
    twist: np.ndarray
    pose_prev: np.ndarray


class RelativeMotion(NamedTuple):
    """Geometry and relative velocity of m nodes and the disc (eqs. 1, 3, 4), (m,) arrays: rx, ry : r = X - c
    [m]; distance : |r| [m]; nx, ny : n = r / |r|; wx, wy : w = v_c + omega z x r - V [m/s];
    normal_rate : delta_dot = n . w [m/s]; slip_velocity : t . w [m/s] with t = z x n."""

    rx: np.ndarray
    ry: np.ndarray
    distance: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    wx: np.ndarray
    wy: np.ndarray
    normal_rate: np.ndarray
    slip_velocity: np.ndarray


def relative_motion(X: np.ndarray, V: np.ndarray, pose, twist) -> RelativeMotion:
    """Nodes at X (m, 2) [m] moving at V (m, 2) [m/s] against the disc at ``pose`` with ``twist``."""
    cx, cy, _ = pose
    vcx, vcy, omega = twist
    rx, ry = X[:, 0] - cx, X[:, 1] - cy
    dist = np.sqrt(rx * rx + ry * ry)
    inv_d = 1.0 / dist
    nx, ny = rx * inv_d, ry * inv_d                 # n; t = z x n = (-ny, nx); z x r = (-ry, rx)
    wx = vcx - omega * ry - V[:, 0]                 # w = v_c + omega z x r - V
    wy = vcy + omega * rx - V[:, 1]
    return RelativeMotion(rx, ry, dist, nx, ny, wx, wy, nx * wx + ny * wy, nx * wy - ny * wx)


class ContactResult(NamedTuple):
    """Interface forces for m candidate nodes and their derivatives.

    force : (m, 2) force on each node [N]; normal, tangential : (m,) F_N and F_t [N];
    penetration : (m,) delta [m], zero out of contact;
    normal_rate, slip_velocity : (m,) delta_dot = n . w and t . w [m/s], the rates of the normal and tangential
    dampers (``relative_motion``);
    state : the updated ContactState; wrench : (3,) (F_x [N], F_y [N], tau [N m]) on the disc about its centre;
    spring_energy : potential energy of the penalty springs [J];
    natural : the ContactModes by the laws themselves, whatever modes were imposed;
    within_bound : (m,) |trial F_t| <= mu F_N, mu = mu_s from stick and mu_k from slip;
    dfdX, dfdV : (m, 2, 2) d force_i / d X_i [N/m], d V_i [N s/m];
    d_theta, d_omega : (m, 2) d force_i / d theta [N/rad], d omega [N s/rad] (through the disc point's motion);
    arm : (m, 2) z x r_i, the lever of node i [m].
    The derivatives are None unless requested.
    """

    force: np.ndarray
    normal: np.ndarray
    tangential: np.ndarray
    penetration: np.ndarray
    normal_rate: np.ndarray
    slip_velocity: np.ndarray
    state: ContactState
    wrench: np.ndarray
    spring_energy: float
    natural: ContactModes
    within_bound: np.ndarray
    dfdX: Optional[np.ndarray] = None
    dfdV: Optional[np.ndarray] = None
    d_theta: Optional[np.ndarray] = None
    d_omega: Optional[np.ndarray] = None
    arm: Optional[np.ndarray] = None

    def force_jacobian(self, P: np.ndarray, T: np.ndarray) -> np.ndarray:
        """d force_i / dz (m, 2, k) for a disc with pose = pose0 + P z and twist = twist0 + T z (P, T: (3, k)),
        the nodes held."""
        return (-np.matmul(self.dfdX, P[:2]) - np.matmul(self.dfdV, T[:2])
                + self.d_theta[:, :, None] * P[2] + self.d_omega[:, :, None] * T[2])

    def wrench_jacobians(self, d_u: np.ndarray, d_z: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d wrench / du (3, 2m) and d wrench / dz (3, k) for node displacements u (X = X0 + u) with
        d force_i / d u_i = ``d_u`` (m, 2, 2), and the disc unknowns z of ``d_z = force_jacobian(P, T)``."""
        arm, f = self.arm, self.force
        lever = np.column_stack([f[:, 1], -f[:, 0]])                       # d(r x f)/dr at fixed f
        moment_u = lever + np.einsum("mi,mij->mj", arm, d_u)
        dW_du = -np.concatenate([d_u.transpose(1, 0, 2).reshape(2, -1), moment_u.reshape(1, -1)], axis=0)
        moment_z = np.einsum("mi,mij->j", arm, d_z) - lever.sum(axis=0) @ P[:2]     # r = X - c
        return dW_du, -np.vstack([d_z.sum(axis=0), moment_z])


def evaluate_contact(params: ContactParameters, radius: float, nodes: NodeMotion, disc: DiscMotion,
                     previous: ContactState, *, modes: ContactModes | None = None,
                     derivatives: bool = True, disc_derivatives: bool = True) -> ContactResult:
    """Evaluate the interface at the end of a step.

    params : penalty gains per unit area and friction coefficients; radius : disc radius R [m];
    nodes, disc : motion of the m candidate nodes (with their tributary areas) and of the disc over the step;
    previous : ContactState of these nodes at the step start;
    modes : optional ContactModes that override detection and the friction test, so that each node keeps one
        smooth branch within a Newton solve;
    derivatives : compute dfdX, dfdV (else None); disc_derivatives : also d_theta, d_omega and arm (else None).
    """
    p = params
    X, V, X_prev, area = nodes
    k_n, r_n, k_t, r_t = node_gains(p, area)
    pose_prev = disc.pose_prev
    cx, cy, theta = disc.pose
    omega = disc.twist[2]
    rx, ry, dist, nx, ny, wx, wy, rate, v_t = relative_motion(X, V, disc.pose, disc.twist)
    inv_d = 1.0 / dist
    penetration = radius - dist
    turn = theta - pose_prev[2]                     # Delta theta over the step [rad]
    dwx = (cx - pose_prev[0]) - turn * ry - (X[:, 0] - X_prev[:, 0])
    dwy = (cy - pose_prev[1]) + turn * rx - (X[:, 1] - X_prev[:, 1])
    # the tangential spring is born relaxed when the node comes into contact: a node that was not in
    # contact at the step start counts no relative tangential motion in this step
    was_active = previous.active.astype(float)
    slip_inc = (nx * dwy - ny * dwx) * was_active

    f_lin = k_n * penetration + r_n * rate
    s0 = previous.elongation * previous.active
    f_trial = k_t * (s0 + slip_inc) + r_t * v_t
    was_sliding = previous.sliding & previous.active
    # in contact: inside the disc and the normal spring-damper in compression (eq. 5)
    nat_touch = (penetration > 0.0) & (f_lin > 0.0)
    mu = p.mu_static + (p.mu_kinetic - p.mu_static) * was_sliding
    within_bound = np.abs(f_trial) <= mu * np.maximum(f_lin, 0.0)
    nat_stick = nat_touch & within_bound
    nat_sign = np.sign(f_trial)
    natural = ContactModes(nat_touch, nat_stick, nat_sign, np.full(len(X), p.mu_kinetic))
    touching, stick, sign, mu_slip = natural if modes is None else modes
    stick = stick & touching
    slip = touching & ~stick
    tf, sf, lf = touching.astype(float), stick.astype(float), slip.astype(float)
    f_n = f_lin * tf
    f_t = f_trial * sf + mu_slip * f_n * sign * lf
    elongation = (s0 + slip_inc) * sf + f_t * (lf / k_t)
    state = ContactState(touching.copy(), slip, elongation)
    fx = f_n * nx - f_t * ny
    fy = f_n * ny + f_t * nx
    force = np.stack([fx, fy], axis=1)
    moment = rx * fy - ry * fx                     # r x f; the disc receives -f_i at r_i
    wrench = -np.array([fx.sum(), fy.sum(), moment.sum()])
    pen_in = penetration * tf
    energy = 0.5 * float(k_n @ (pen_in * pen_in)) + 0.5 * float(k_t @ (elongation * elongation))
    result = dict(force=force, normal=f_n, tangential=f_t, penetration=pen_in, normal_rate=rate, slip_velocity=v_t,
                  state=state, wrench=wrench,
                  spring_energy=energy, natural=natural, within_bound=within_bound)
    if not derivatives:
        return ContactResult(**result)

    # gradients of F_N and F_t wrt r (w, Delta w held), w and Delta w
    kr = r_n * v_t * inv_d
    gnr_x, gnr_y = (-k_n * nx - kr * ny) * tf, (-k_n * ny + kr * nx) * tf
    gnw_x, gnw_y = r_n * nx * tf, r_n * ny * tf
    c_stick = -(k_t * (nx * dwx + ny * dwy) * was_active + r_t * rate) * inv_d * sf
    mu_s = mu_slip * sign * lf
    gtr_x, gtr_y = -c_stick * ny + mu_s * gnr_x, c_stick * nx + mu_s * gnr_y
    rt, kt = r_t * sf, k_t * sf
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
    x00 = r00 + omega * w01 + turn * d01 - d00
    x01 = r01 - omega * w00 - turn * d00 - d01
    x10 = r10 + omega * w11 + turn * d11 - d10
    x11 = r11 - omega * w10 - turn * d10 - d11
    m = len(X)
    dfdX = np.stack([x00, x01, x10, x11], axis=1).reshape(m, 2, 2)
    dfdV = -np.stack([w00, w01, w10, w11], axis=1).reshape(m, 2, 2)
    if not disc_derivatives:
        return ContactResult(**result, dfdX=dfdX, dfdV=dfdV)
    jrx, jry = -ry, rx                              # J r = z x r
    d_theta = np.stack([d00 * jrx + d01 * jry, d10 * jrx + d11 * jry], axis=1)
    d_omega = np.stack([w00 * jrx + w01 * jry, w10 * jrx + w11 * jry], axis=1)
    return ContactResult(**result, dfdX=dfdX, dfdV=dfdV, d_theta=d_theta, d_omega=d_omega,
                         arm=np.stack([jrx, jry], axis=1))
