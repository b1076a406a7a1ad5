"""Disc.fmu (instance "disc"): the rigid planar disc of ``disc/`` as a co-simulation slave.

Ports (bond-graph convention of softroll): efforts in ``contact.F_x``, ``contact.F_y`` [N], ``contact.tau``
[N.m] (wrench of the layer on the disc, about its centre) and ``actuator.F`` [N]; flows and displacements
out ``contact.{x, y, theta, v_x, v_y, omega}``, ``actuator.{x, v}``; momenta and kinetic energy out.
Efforts are held constant over a step, for which ``disc.step`` is exact; no output depends directly on an
input. Parameters: ``mass``, ``radius``, ``gravity`` and the initial pose and twist
``x0, y0, theta0, v_x0, v_y0, omega0``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softroll import disc
from softroll.disc import DiscParameters, DiscState, kinetic_energy, momenta, step
from softroll.fmu_src import SoftrollSlave, Var
from softroll.schema import parameter, validate


@dataclass(frozen=True)
class InitialState:
    """Initial pose (x0 [m], y0 [m], theta0 [rad]) and twist (v_x0, v_y0 [m/s], omega0 [rad/s]) of the disc."""

    x0: float = parameter(unit="m", doc="initial x of the disc centre")
    y0: float = parameter(unit="m", doc="initial y of the disc centre")
    theta0: float = parameter(unit="rad", doc="initial rotation angle, counter-clockwise")
    v_x0: float = parameter(unit="m/s", doc="initial velocity of the centre along x")
    v_y0: float = parameter(unit="m/s", doc="initial velocity of the centre along y")
    omega0: float = parameter(unit="rad/s", doc="initial angular velocity, counter-clockwise")

    def __post_init__(self) -> None:
        validate(self)
INPUTS = (
    Var("contact.F_x", "N", "contact force on the disc along x (effort in)"),
    Var("contact.F_y", "N", "contact force on the disc along y (effort in)"),
    Var("contact.tau", "N.m", "contact moment on the disc about its centre, counter-clockwise (effort in)"),
    Var("actuator.F", "N", "actuator force F_c on the disc centre along +x (effort in)"),
)
OUTPUTS = (
    Var("contact.x", "m", "x of the disc centre"),
    Var("contact.y", "m", "y of the disc centre"),
    Var("contact.theta", "rad", "rotation angle of the disc, counter-clockwise"),
    Var("contact.v_x", "m/s", "velocity of the disc centre along x (flow out)"),
    Var("contact.v_y", "m/s", "velocity of the disc centre along y (flow out)"),
    Var("contact.omega", "rad/s", "angular velocity of the disc, counter-clockwise (flow out)"),
    Var("actuator.x", "m", "x of the disc centre, the actuator displacement"),
    Var("actuator.v", "m/s", "velocity of the disc centre along x (actuator flow out)"),
    Var("p_x", "kg.m/s", "linear momentum along x"),
    Var("p_y", "kg.m/s", "linear momentum along y"),
    Var("L_z", "kg.m2/s", "angular momentum about the centre, counter-clockwise"),
    Var("kinetic_energy", "J", "kinetic energy of the disc"),
)


class Disc(SoftrollSlave):
    """Rigid planar disc pushed by the actuator and carried by the layer's contact wrench."""

    description = "Rigid planar disc (Narwal & Gupta): I-fields m and I_D = m R^2/2, weight and actuator efforts"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.check_bundled(disc)
        self.disc_group = self.add_parameters(DiscParameters)
        self.initial_group = self.add_parameters(InitialState)
        self.efforts = self.add_inputs(INPUTS)
        self.out = self.add_outputs(OUTPUTS)
        self.params = self.disc_group.build()
        self.state = self._initial_state(self.initial_group.build())
        self._publish()   # the outputs' start values are those of the start parameters

    @staticmethod
    def _initial_state(init: InitialState) -> DiscState:
        return DiscState(pose=np.array([init.x0, init.y0, init.theta0]),
                         twist=np.array([init.v_x0, init.v_y0, init.omega0]))

    def initialize(self) -> None:
        self.params = self.disc_group.build()
        self.state = self._initial_state(self.initial_group.build())
        self._publish()

    def advance(self, t: float, dt: float) -> None:
        self.state = step(self.params, self.state, self.efforts[:3], self.efforts[3], dt)
        self._publish()

    def _publish(self) -> None:
        pose, twist = self.state.pose, self.state.twist
        self.out[:] = (*pose, *twist, pose[0], twist[0], *momenta(self.params, twist),
                       kinetic_energy(self.params, twist))

    def get_model_state(self) -> dict[str, np.ndarray]:
        """pose (x [m], y [m], theta [rad]) and twist (v_x [m/s], v_y [m/s], omega [rad/s]); the parameters
        are restored as FMI variables."""
        return {"pose": self.state.pose.copy(), "twist": self.state.twist.copy()}

    def set_model_state(self, fields: dict[str, np.ndarray] | None) -> None:
        if fields is None:              # before initialisation: the model is built at exit-initialisation
            return
        self.expect_fields(fields, {"pose": np.zeros(3), "twist": np.zeros(3)})
        self.params, self.state = self.disc_group.build(), DiscState(pose=fields["pose"], twist=fields["twist"])

    def snapshot_model(self) -> DiscState:
        return self.state               # never modified in place: ``step`` returns a new DiscState

    def rollback_model(self, saved: DiscState) -> None:
        self.state = saved
