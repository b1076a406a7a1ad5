"""Physical parameters of the rigid planar disc.

In the multibond graph of the disc (paper, Fig. 1) the parameters fill the two storage
elements of the body: the translational I-field ``I: m`` on the centre-velocity junction and
the rotational I-field ``I: I_D`` on the angular-velocity junction, with ``I_D = m R^2 / 2``
for a uniform disc about its centre of mass. ``gravity`` sizes the weight effort source
``e_2 = (0, -m g)`` of eq. (10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: standard gravitational acceleration g [m/s2]
STANDARD_GRAVITY = 9.81


def _check(name: str, value: float, unit: str, *, strict: bool) -> float:
    """Return ``value`` as float; raise ValueError unless finite and > 0 (strict) or >= 0."""
    bound = "> 0" if strict else ">= 0"
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number {bound} {unit}, got {value!r}") from None
    if not math.isfinite(number) or number < 0.0 or (strict and number == 0.0):
        raise ValueError(f"{name} must be a finite number {bound} {unit}, got {value!r}")
    return number


@dataclass(frozen=True)
class DiscParameters:
    """Uniform rigid disc.

    Parameters
    ----------
    mass : float
        Disc mass m, the translational inertia ``I: m`` [kg]; must be > 0.
    radius : float
        Disc radius R [m]; must be > 0.
    gravity : float
        Gravitational acceleration g, acting along -y [m/s2]; must be >= 0.
    """

    mass: float
    radius: float
    gravity: float = STANDARD_GRAVITY

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass", _check("mass", self.mass, "kg", strict=True))
        object.__setattr__(self, "radius", _check("radius", self.radius, "m", strict=True))
        object.__setattr__(self, "gravity", _check("gravity", self.gravity, "m/s2", strict=False))

    @property
    def inertia(self) -> float:
        """Polar moment of inertia about the centre, ``I_D = m R^2 / 2`` [kg m2]."""
        return 0.5 * self.mass * self.radius**2

    @property
    def weight(self) -> float:
        """Weight magnitude ``m g`` [N] (the effort acts along -y)."""
        return self.mass * self.gravity
