"""Case 1 statics: the disc resting on the layer at a given x under a weight W.

The weight is applied in load increments, as when a disc is set down gently, because the tangential
springs remember the path: each increment solves the disc height and the layer displacement by
Newton's method on the condensed interface (the layer is linear, K u = f_contact). The disc is held at
its x and at theta = 0; the horizontal force and the moment that this needs are reported.

A load that sinks the disc beyond the small-strain range of the layer (``softlayer.validity``) is refused
at the first increment that does, with a ``ModelRangeError`` naming the load.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contact import ContactState
from .interface import ConvergenceError, DiscLaw, DiscUnknowns, SurfaceStep, solve_surface, within
from .model import LayerModel
from .parameters import ContactParameters, check_range
from .validity import check_sinkage

__all__ = ["StaticSolution", "solve_static", "contact_width"]


@dataclass
class StaticSolution:
    """Static equilibrium of the disc on the layer.

    pose : (x [m], y [m], theta [rad]) of the disc centre; u : free displacement vector [m];
    state : ContactState of all top nodes; normal, tangential : (n_top,) F_N, F_t [N];
    wrench : (3,) force and moment of the layer on the disc [N, N, N m]; residual : relative force residual.
    """

    weight: float
    pose: np.ndarray
    u: np.ndarray
    state: ContactState
    normal: np.ndarray
    tangential: np.ndarray
    wrench: np.ndarray
    residual: float
    max_deformation: float      # largest downward top-node displacement [m]
    sinkage: float              # (H + R) - y, the disc's descent from first touch [m]
    contact_nodes: int
    contact_width: float        # span between the outermost contact nodes [m]
    spring_energy: float        # penalty springs [J]


def contact_width(x_positions: np.ndarray, active: np.ndarray | None = None) -> float:
    """Span [m] between the outermost nodes in contact, the ``active`` ones (default: all) of ``x_positions``
    (0 with fewer than two)."""
    xs = x_positions if active is None else x_positions[active]
    return float(xs.max() - xs.min()) if xs.size > 1 else 0.0


def solve_static(model: LayerModel, contact: ContactParameters, radius: float, x: float, weight: float,
                 load_steps: int = 8, margin: float = 5e-4) -> StaticSolution:
    """Equilibrium of a disc of radius [m] at horizontal position x [m] under weight [N] (>= 0).

    Raises ``softlayer.validity.ExcessiveIndentationError`` (a ``ModelRangeError``, a ValueError) naming the weight
    where it sinks the disc beyond MAX_INDENTATION of the layer's thickness."""
    p = model.params
    check_range("radius", radius, "m", gt=0)
    check_range("weight", weight, "N", ge=0)
    check_range("x", x, "m", ge=0, le=p.length)
    if load_steps < 1:
        raise ValueError(f"load_steps must be >= 1, got {load_steps}")
    op = model.static_operator
    top0 = model.top_positions
    n_top = model.n_top
    state = ContactState.empty(n_top)
    f_top = np.zeros((n_top, 2))
    if not np.any(np.abs(top0[:, 0] - x) < radius):
        element = p.length / p.nx
        raise ValueError(f"the mesh is too coarse for the disc: no top-surface node lies within its radius "
                         f"R = {radius:g} m of x = {x:g} m (elements of {element * 1e3:g} mm); nx must give elements "
                         f"shorter than 2 R, nx > {p.length / (2 * radius):g} (got nx = {p.nx})")
    y = _first_touch_height(top0, x, radius)
    pose_prev = np.array([x, y, 0.0])
    X_prev = top0.copy()
    u_top = np.zeros((n_top, 2))
    pose0 = np.array([x, 0.0, 0.0])
    twist0 = np.zeros(3)
    P = np.array([[0.0], [1.0], [0.0]])

    sink_guess = _winkler_sinkage(model, radius, weight / load_steps)
    for step_no, load in enumerate(weight * np.arange(1, load_steps + 1) / load_steps, start=1):
        if load == 0.0:
            break
        if step_no > 1:   # thin-layer scaling: sinkage ~ load^(2/3)
            sink_guess = (p.thickness + radius - y) * ((step_no / (step_no - 1)) ** (2.0 / 3.0) - 1.0)
        y -= sink_guess
        disc = DiscUnknowns(pose0=pose0, twist0=twist0, P=P, T=np.zeros((3, 1)), law=DiscLaw.force_balance(1, load),
                            z0=np.array([y]))
        near = state.active | within(top0 + u_top, (x, y), radius + margin)
        # u = K^-1 E f: with every loaded node among the candidates, the free response is zero
        step = SurfaceStep(u_free=np.zeros((n_top, 2)), X0=top0, X_prev=X_prev, velocity_gain=0.0,
                           velocity_offset=np.zeros((n_top, 2)), state=state, pose_prev=pose_prev,
                           area=model.top_area)
        sol, cand, u_top, u, _ = solve_surface(contact, radius, op, step, disc, u_guess=u_top, near=near,
                                               tol=1e-15)
        y = sol.z[0]
        check_sinkage(p, p.thickness + radius - y, weight, reached=load)
        f_top = np.zeros((n_top, 2))
        f_top[cand] = sol.contact.force
        new_state = ContactState.empty(n_top)
        new_state.put(cand, sol.contact.state)
        state = new_state
        X_prev = top0 + u_top
        pose_prev = np.array([x, y, 0.0])

    if weight == 0.0:
        u = np.zeros(model.n_free)
    residual = np.linalg.norm(model.stiffness @ u - _top_load(model, f_top)) / max(np.linalg.norm(f_top), 1e-300)
    normal = np.zeros(n_top)
    tangential = np.zeros(n_top)
    wrench = np.zeros(3)
    spring_energy = 0.0
    if weight > 0:
        normal[cand], tangential[cand] = sol.contact.normal, sol.contact.tangential
        wrench, spring_energy = sol.contact.wrench, sol.contact.spring_energy
        if abs(wrench[1] - weight) > 1e-8 * weight + 1e-12:
            raise ConvergenceError(f"static solve missed vertical equilibrium: {wrench[1]:.12g} N vs {weight:.12g} N")
    uy = u[model.top_dofs[:, 1]]
    return StaticSolution(weight, np.array([x, y, 0.0]), u, state, normal, tangential, wrench, float(residual),
                          float(max(-uy.min(), 0.0)), p.thickness + radius - y, int(state.active.sum()),
                          contact_width(top0[:, 0] + u[model.top_dofs[:, 0]], state.active), spring_energy)


def _first_touch_height(positions: np.ndarray, x: float, radius: float) -> float:
    """Height [m] of the disc centre at which the disc first touches a node when lowered at x."""
    dx = positions[:, 0] - x
    near = np.abs(dx) < radius
    return float(np.max(positions[near, 1] + np.sqrt(radius**2 - dx[near] ** 2)))


def _winkler_sinkage(model: LayerModel, radius: float, load: float) -> float:
    """Sinkage [m] of a cylinder on a thin Winkler layer of modulus E / ((1 - nu^2) H), a first guess:
    load = (4 sqrt(2) / 3) k b sqrt(R) delta^(3/2)."""
    p = model.params
    k = p.youngs_modulus / ((1.0 - p.poisson_ratio**2) * p.thickness)
    return (load / (4.0 * np.sqrt(2.0) / 3.0 * k * p.width * np.sqrt(radius))) ** (2.0 / 3.0)


def _top_load(model: LayerModel, f_top: np.ndarray) -> np.ndarray:
    """Free-DOF load vector [N] from forces on the top nodes."""
    load = np.zeros(model.n_free)
    load[model.top_dofs.ravel()] = f_top.ravel()
    return load
