"""The paper's scenarios as configurations: Case 1 settling and Case 2 rolling (defaults with units)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controller import PDGains, RestToRestTrajectory, TrajectoryController
from disc import DiscParameters
from softlayer import ContactParameters, LayerParameters
from softlayer.paper_data import FIG7_TIMES_S
from softlayer.parameters import check_range

__all__ = ["RollConfig", "SettleConfig", "SERIES_UNITS"]

# units of the time-series columns written by the roll and settle runs
SERIES_UNITS = {"t": "s", "x": "m", "y": "m", "theta": "rad", "vx": "m/s", "vy": "m/s", "omega": "rad/s",
                "p_x": "kg.m/s", "p_y": "kg.m/s", "L_z": "kg.m2/s", "F_c": "N", "x_d": "m", "contact_nodes": "1",
                "contact_width": "m", "max_deformation": "m", "F_x": "N", "F_y": "N", "tau": "N.m",
                "sinkage": "m"}


@dataclass(frozen=True)
class RollConfig:
    """Case 2: the disc rolls from static equilibrium at x0 along the rest-to-rest trajectory.

    x0 [m], travel X_T [m], duration T [s], t_start t0 [s], stop_time [s], kp K39 [N/m], kd R40 [N s/m],
    step [s] of the monolithic reference, snapshot_times [s] for Fig. 7, frame_interval [s] of the animation.
    """

    layer: LayerParameters = field(default_factory=LayerParameters)
    contact: ContactParameters = field(default_factory=ContactParameters)
    disc: DiscParameters = field(default_factory=DiscParameters)
    x0: float = 0.075
    travel: float = 0.1
    duration: float = 1.0
    t_start: float = 0.0
    stop_time: float = 2.0
    kp: float = 5000.0
    kd: float = 300.0
    step: float = 1.25e-3           # converged: halving it changes x, sinkage and L_z by < 0.1 % (tests)
    snapshot_times: tuple = FIG7_TIMES_S
    frame_interval: float = 0.04

    def __post_init__(self) -> None:
        length = self.layer.length
        check_range("x0", self.x0, "m", gt=0, lt=length)
        check_range("x0 + travel", self.x0 + self.travel, "m", gt=0, lt=length)
        check_range("stop_time", self.stop_time, "s", gt=0)
        check_range("step", self.step, "s", gt=0, le=self.stop_time)
        for t in self.snapshot_times:
            check_range("snapshot time", t, "s", ge=0)
        # Fig. 7 times after the stop time are dropped, so a short run keeps the defaults
        object.__setattr__(self, "snapshot_times", tuple(t for t in self.snapshot_times if t <= self.stop_time))
        self.controller()          # validates the trajectory and the gains

    def controller(self) -> TrajectoryController:
        return TrajectoryController(RestToRestTrajectory(self.x0, self.travel, self.duration, self.t_start),
                                    PDGains(self.kp, self.kd))

    @property
    def n_steps(self) -> int:
        """Steps of the reference; the last one is shortened to land on stop_time."""
        return int(np.ceil(self.stop_time / self.step - 1e-9))


@dataclass(frozen=True)
class SettleConfig:
    """Case 1 dynamics: the disc of weight W [N] released at rest touching the undeformed layer at x [m]."""

    weight: float = 49.05
    x: float | None = None          # default: the centre of the layer
    duration: float = 2.0
    step: float = 1e-3
    layer: LayerParameters = field(default_factory=LayerParameters)
    contact: ContactParameters = field(default_factory=ContactParameters)
    radius: float = 0.05

    def __post_init__(self) -> None:
        check_range("weight", self.weight, "N", gt=0)
        check_range("duration", self.duration, "s", gt=0)
        check_range("step", self.step, "s", gt=0, le=self.duration)
        check_range("radius", self.radius, "m", gt=0)
        if self.x is not None:
            check_range("x", self.x, "m", ge=0, le=self.layer.length)

    @property
    def position(self) -> float:
        return self.layer.length / 2 if self.x is None else self.x

    def disc(self) -> DiscParameters:
        return DiscParameters(mass=self.weight / 9.81, radius=self.radius, gravity=9.81)
