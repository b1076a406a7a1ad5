"""Kinematics and dynamics of the rigid planar disc (paper, eqs. (1), (10), (11)).

Bond-graph view: the twist ``(v_x, v_y, omega)`` is the flow on the 1-junctions of the centre
velocity and of the angular velocity. The I-fields ``I: m`` and ``I: I_D`` store the momenta
``p = m v_C`` and ``L_z = I_D omega``. The transformer ``MTF: [r_CP x]`` of eq. (1) maps the
angular velocity to the velocity of a body point P relative to the centre,
``v_P = v_C - [r_CP x] omega`` (planar: ``v_P = (v_x - omega r_y, v_y + omega r_x)``). The
efforts on the body junctions are the contact wrench, the weight ``(0, -m g)`` and the actuator
force F_c along +x at the centre, eqs. (10)-(11). Positive theta and omega are counter-clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .parameters import DiscParameters


def _vector3(name: str, value: object, unit: str) -> np.ndarray:
    """Return ``value`` as a finite float array of shape (3,); raise ValueError otherwise."""
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 finite numbers {unit}, got {value!r}") from None
    if array.shape != (3,) or not all(map(math.isfinite, array.tolist())):
        raise ValueError(f"{name} must be 3 finite numbers {unit}, got {value!r}")
    return array


def _scalar(name: str, value: object, unit: str) -> float:
    """Return ``value`` as a finite float; raise ValueError otherwise."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number [{unit}], got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} must be a finite number [{unit}], got {value!r}")
    return number


@dataclass
class DiscState:
    """Configuration and flow state of the disc.

    Parameters
    ----------
    pose : ndarray, shape (3,)
        ``(x [m], y [m], theta [rad])`` of the centre in the inertial frame; theta CCW positive.
    twist : ndarray, shape (3,)
        ``(v_x [m/s], v_y [m/s], omega [rad/s])``; omega CCW positive.
    """

    pose: np.ndarray = field(default_factory=lambda: np.zeros(3))
    twist: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self.pose = _vector3("pose", self.pose, "(x [m], y [m], theta [rad])")
        self.twist = _vector3("twist", self.twist, "(v_x [m/s], v_y [m/s], omega [rad/s])")

    @classmethod
    def _checked(cls, pose: np.ndarray, twist: np.ndarray) -> "DiscState":
        """A state from a pose and twist already known to be finite float arrays of shape (3,)."""
        state = cls.__new__(cls)
        state.pose, state.twist = pose, twist
        return state


def rim_velocity(twist: object, r_cp: object) -> np.ndarray:
    """Velocity of body points P_i, eq. (1): ``v_P = v_C - [r_CP x] omega``.

    Parameters
    ----------
    twist : array_like, shape (3,)
        ``(v_x [m/s], v_y [m/s], omega [rad/s])`` of the disc.
    r_cp : array_like, shape (n, 2) or (2,)
        Positions of the points relative to the centre C, inertial frame [m].

    Returns
    -------
    ndarray, shape (n, 2)
        ``(v_x - omega r_y, v_y + omega r_x)`` for each point [m/s] (n = 1 for a (2,) input).
    """
    v_x, v_y, omega = _vector3("twist", twist, "(v_x [m/s], v_y [m/s], omega [rad/s])")
    try:
        r = np.atleast_2d(np.array(r_cp, dtype=float))
    except (TypeError, ValueError):
        raise ValueError(f"r_cp must be finite numbers of shape (n, 2) or (2,) [m], got {r_cp!r}") from None
    if r.ndim != 2 or r.shape[1] != 2 or not np.all(np.isfinite(r)):
        raise ValueError(f"r_cp must be finite numbers of shape (n, 2) or (2,) [m], got shape {r.shape}")
    return np.column_stack((v_x - omega * r[:, 1], v_y + omega * r[:, 0]))


def momenta(params: DiscParameters, twist: object) -> tuple[float, float, float]:
    """Momenta stored in the I-fields: ``(p_x, p_y, L_z) = (m v_x, m v_y, I_D omega)``.

    Parameters
    ----------
    params : DiscParameters
        Disc mass [kg] and radius [m].
    twist : array_like, shape (3,)
        ``(v_x [m/s], v_y [m/s], omega [rad/s])``.

    Returns
    -------
    tuple of float
        ``p_x [kg m/s], p_y [kg m/s], L_z [kg m2/s]`` (L_z about the centre, CCW positive).
    """
    v_x, v_y, omega = _vector3("twist", twist, "(v_x [m/s], v_y [m/s], omega [rad/s])")
    return params.mass * v_x, params.mass * v_y, params.inertia * omega


def kinetic_energy(params: DiscParameters, twist: object) -> float:
    """Energy stored in the I-fields, ``m |v_C|^2 / 2 + I_D omega^2 / 2`` [J]."""
    v_x, v_y, omega = _vector3("twist", twist, "(v_x [m/s], v_y [m/s], omega [rad/s])")
    return 0.5 * params.mass * (v_x**2 + v_y**2) + 0.5 * params.inertia * omega**2


def step(
    params: DiscParameters,
    state: DiscState,
    contact_wrench: object,
    actuator_force: float,
    dt: float,
) -> DiscState:
    """Advance the disc over ``dt`` with all efforts held constant (eqs. (10)-(11)).

    Parameters
    ----------
    params : DiscParameters
        Disc mass [kg], radius [m] and gravity [m/s2].
    state : DiscState
        State at the start of the step; not modified.
    contact_wrench : array_like, shape (3,)
        ``(F_x [N], F_y [N], tau [N m])`` exerted on the disc by the layer, moment about the
        centre, CCW positive. Weight is NOT included: the step adds ``-m g`` along y itself.
    actuator_force : float
        Controller force F_c along +x at the centre [N].
    dt : float
        Step size [s]; must be finite and >= 0.

    Returns
    -------
    DiscState
        State after ``dt``: ``q + v dt + a dt^2 / 2`` and ``v + a dt``, exact for constant efforts.

    Raises
    ------
    ValueError
        On invalid arguments, or where the step overflows to a pose or twist that is not finite (a dt far
        beyond any co-simulation step, e.g. 1e300 s, or efforts near the float range).
    """
    if not isinstance(state, DiscState):
        raise TypeError(f"state must be a DiscState, got {type(state).__name__}")
    f_x, f_y, tau = _vector3("contact_wrench", contact_wrench, "(F_x [N], F_y [N], tau [N m])")
    f_c = _scalar("actuator_force", actuator_force, "N")
    dt = _scalar("dt", dt, "s")
    if dt < 0.0:
        raise ValueError(f"dt must be a finite number >= 0 s, got {dt!r}")
    accel = np.array(
        [(f_x + f_c) / params.mass, f_y / params.mass - params.gravity, tau / params.inertia]
    )
    try:
        pose = state.pose + state.twist * dt + 0.5 * accel * dt**2
    except OverflowError:           # dt**2 beyond the float range: a ValueError naming dt, not an OverflowError
        raise ValueError(f"pose must be finite after the step, but a step of dt = {dt!r} s overflows it "
                         f"(dt^2 is beyond the float range): dt is out of range") from None
    twist = state.twist + accel * dt
    if not all(map(math.isfinite, pose.tolist() + twist.tolist())):
        return DiscState(pose=pose, twist=twist)    # raises the ValueError that names the pose or twist
    return DiscState._checked(pose, twist)
