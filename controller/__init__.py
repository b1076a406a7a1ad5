"""Controller: 7th-order rest-to-rest set point and the PD law ``C: K39`` + ``R: R40`` (eqs. (12)-(17))."""

from .pd import ControllerOutput, PDGains, TrajectoryController, pd_force
from .trajectory import RestToRestTrajectory

__all__ = [
    "RestToRestTrajectory",
    "PDGains",
    "ControllerOutput",
    "pd_force",
    "TrajectoryController",
]
