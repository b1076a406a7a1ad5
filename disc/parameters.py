"""Physical parameters of the rigid planar disc.

In the multibond graph of the disc (paper, Fig. 1) the parameters fill the two storage
elements of the body: the translational I-field ``I: m`` on the centre-velocity junction and
the rotational I-field ``I: I_D`` on the angular-velocity junction, with ``I_D = m R^2 / 2``
for a uniform disc about its centre of mass. ``gravity`` sizes the weight effort source
``e_2 = (0, -m g)`` of eq. (10).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..schema import parameter, validate

#: standard gravitational acceleration g [m/s2]
STANDARD_GRAVITY = 9.81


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

    mass: float = parameter(unit="kg", gt=0, doc="disc mass m, the translational inertia I: m",
                            source="choice: 49.05 N in Case 2")
    radius: float = parameter(unit="m", gt=0, doc="disc radius R", source="choice (the paper gives none)")
    gravity: float = parameter(STANDARD_GRAVITY, unit="m/s2", ge=0, doc="gravitational acceleration g, along -y",
                               source="standard gravity")

    def __post_init__(self) -> None:
        validate(self)

    @property
    def inertia(self) -> float:
        """Polar moment of inertia about the centre, ``I_D = m R^2 / 2`` [kg m2]."""
        return 0.5 * self.mass * self.radius**2

    @property
    def weight(self) -> float:
        """Weight magnitude ``m g`` [N] (the effort acts along -y)."""
        return self.mass * self.gravity
