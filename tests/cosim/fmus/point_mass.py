"""Test FMU: point mass on a line (flow side of a mechanical power bond).

Input force F [N] (held over the step); outputs position x [m] and velocity v [m/s].
The step is exact for a constant force: x += v h + F h^2 / (2 m), v += F h / m.
"""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Variability
from pythonfmu.enums import Fmi2Status

from fmi_units import UnitReal, UnitSlave


class PointMass(UnitSlave):
    description = "point mass m [kg] under a force F [N]"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.m = 1.0
        self.x0 = 0.0
        self.v0 = 0.0
        self.F = 0.0
        self.x = 0.0
        self.v = 0.0
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)
        self.register_variable(UnitReal("m", "kg", description="mass [kg]", **par))
        # Setting an initial value also sets the state, whenever it is set.
        self.register_variable(UnitReal("x0", "m", description="initial position [m]",
                                        setter=self._set_x0, **par))
        self.register_variable(UnitReal("v0", "m/s", description="initial velocity [m/s]",
                                        setter=self._set_v0, **par))
        self.register_variable(UnitReal("F", "N", description="force on the mass [N]",
                                        causality=Fmi2Causality.input))
        out = dict(causality=Fmi2Causality.output, initial=Fmi2Initial.exact)
        self.register_variable(UnitReal("x", "m", description="position [m]", **out))
        self.register_variable(UnitReal("v", "m/s", description="velocity [m/s]", **out))
        self.register_variable(UnitReal("kinetic_energy", "J", description="kinetic energy [J]",
                                        getter=lambda: 0.5 * self.m * self.v**2, **out))

    def _set_x0(self, value: float) -> None:
        self.x0 = self.x = value

    def _set_v0(self, value: float) -> None:
        self.v0 = self.v = value

    def _get_fmu_state(self):
        return {"x": self.x, "v": self.v, "F": self.F}

    def _set_fmu_state(self, state):
        self.x, self.v, self.F = state["x"], state["v"], state["F"]

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            a = self.F / self.m
            self.x += self.v * step_size + 0.5 * a * step_size**2
            self.v += a * step_size
            return True
        except Exception as exc:  # pythonfmu would lose the message
            self.log(f"do_step failed: {exc!r}", Fmi2Status.error)
            return False
