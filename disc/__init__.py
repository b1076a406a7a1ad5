"""Rigid planar disc: the I-fields ``I: m`` and ``I: I_D`` and the transformer ``MTF: [r x]`` of eq. (1)."""

from .parameters import STANDARD_GRAVITY, DiscParameters
from .rigid_disc import DiscState, kinetic_energy, momenta, rim_velocity, step

__all__ = ["STANDARD_GRAVITY", "DiscParameters", "DiscState", "rim_velocity", "momenta", "kinetic_energy", "step"]
