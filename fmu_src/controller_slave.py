"""Controller.fmu (instance "controller"): the PD controller of ``controller/`` as a co-simulation slave.

Inputs the measured flow and displacement of the actuator bond, ``actuator.x`` [m] and ``actuator.v``
[m/s]; outputs the effort ``actuator.F`` [N] = F_c = kp (x_d - x) + kd (v_d - v) and the set points
``x_d``, ``v_d`` and the error ``x_d - x``. The law has no state: the outputs are evaluated at the
instance's current time from the current inputs when they are read, once after each step or set of an
input (direct feedthrough, declared in the model structure), so a master that sets the inputs at a
communication point reads the matching force. ``fmi2GetDirectionalDerivative`` gives that feedthrough:
dF/dx = -kp, dF/dv = -kd, d error/dx = -1.
Parameters: ``trajectory.{start, travel, duration, t_start}`` and the gains ``kp``, ``kd``.
"""
from __future__ import annotations

from softroll import controller
from softroll.controller import PDGains, RestToRestTrajectory, TrajectoryController
from softroll.fmu_src import SoftrollSlave, Var

INPUTS = (
    Var("actuator.x", "m", "measured x of the disc centre"),
    Var("actuator.v", "m/s", "measured velocity of the disc centre along x (flow in)"),
)
OUTPUTS = (
    Var("actuator.F", "N", "actuator force F_c on the disc centre along +x (effort out)",
        depends=("actuator.x", "actuator.v")),
    Var("x_d", "m", "desired position of the disc centre"),
    Var("v_d", "m/s", "desired velocity of the disc centre"),
    Var("error", "m", "position error x_d - x", depends=("actuator.x",)),
)


class Controller(SoftrollSlave):
    """PD law tracking the 7th-order rest-to-rest trajectory."""

    description = "PD controller (C: K39, R: R40) tracking a 7th-order rest-to-rest trajectory, eqs. (12)-(17)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.check_bundled(controller)
        self.trajectory_group = self.add_parameters(RestToRestTrajectory, prefix="trajectory.")
        self.gains_group = self.add_parameters(PDGains)
        self.measured = self.add_inputs(INPUTS)
        self.law = TrajectoryController(self.trajectory_group.build(), self.gains_group.build())
        self.out = self.add_outputs(OUTPUTS, refresh=self._evaluate)

    def initialize(self) -> None:
        self.law = TrajectoryController(self.trajectory_group.build(), self.gains_group.build())

    def advance(self, t: float, dt: float) -> None:
        """Nothing to integrate: the base class advances the time, the outputs follow on the next read."""

    def _evaluate(self) -> None:
        result = self.law(self.time, *self.measured)
        self.out[:] = (result.force, result.x_d, result.v_d, result.error)

    def feedthrough_derivatives(self) -> dict[tuple[str, str], float]:
        """dF/dx = -kp [N/m], dF/dv = -kd [N s/m], d error/dx = -1: the law is linear in the inputs."""
        dF_dx, dF_dv = self.law.force_derivatives()
        return {("actuator.F", "actuator.x"): dF_dx, ("actuator.F", "actuator.v"): dF_dv, ("error", "actuator.x"): -1.0}

    def set_model_state(self, fields: dict | None) -> None:
        """The law has no state of its own: rebuilt from the restored parameters once initialised."""
        if fields is not None:
            self.expect_fields(fields, {})
            self.law = TrajectoryController(self.trajectory_group.build(), self.gains_group.build())
