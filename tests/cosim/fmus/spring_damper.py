"""Test FMU: linear spring-damper between two ends a and b (effort side of two mechanical bonds).

Inputs end velocities v_a, v_b [m/s] (held over the step); outputs the forces on the ends
F_a = -(k s + d (v_a - v_b)) [N] and F_b = -F_a [N], where s [m] is the elongation beyond rest,
ds/dt = v_a - v_b (integrated exactly for held inputs). Leave end b unconnected to ground it.
"""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Variability
from pythonfmu.enums import Fmi2Status

from fmi_units import UnitReal, UnitSlave


class SpringDamper(UnitSlave):
    description = "spring k [N/m] and damper d [N s/m] between ends a and b"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 1.0
        self.d = 0.0
        self.s0 = 0.0
        self.s = 0.0
        self.v_a = 0.0
        self.v_b = 0.0
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)
        self.register_variable(UnitReal("k", "N/m", description="stiffness [N/m]", **par))
        self.register_variable(UnitReal("d", "N.s/m", description="damping [N s/m]", **par))
        self.register_variable(UnitReal("s0", "m", description="initial elongation [m]",
                                        setter=self._set_s0, **par))
        inp = dict(causality=Fmi2Causality.input)
        self.register_variable(UnitReal("v_a", "m/s", description="velocity of end a [m/s]", **inp))
        self.register_variable(UnitReal("v_b", "m/s", description="velocity of end b [m/s]", **inp))
        out = dict(causality=Fmi2Causality.output, initial=Fmi2Initial.exact)
        self.register_variable(UnitReal("F_a", "N", description="force on end a [N]",
                                        getter=lambda: -self._tension(), **out))
        self.register_variable(UnitReal("F_b", "N", description="force on end b [N]",
                                        getter=self._tension, **out))
        self.register_variable(UnitReal("s", "m", description="elongation [m]", **out))
        self.register_variable(UnitReal("potential_energy", "J", description="spring energy [J]",
                                        getter=lambda: 0.5 * self.k * self.s**2, **out))

    def _tension(self) -> float:
        return self.k * self.s + self.d * (self.v_a - self.v_b)

    def _set_s0(self, value: float) -> None:
        self.s0 = self.s = value

    def _get_fmu_state(self):
        return {"s": self.s, "v_a": self.v_a, "v_b": self.v_b}

    def _set_fmu_state(self, state):
        self.s, self.v_a, self.v_b = state["s"], state["v_a"], state["v_b"]

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            self.s += (self.v_a - self.v_b) * step_size
            return True
        except Exception as exc:
            self.log(f"do_step failed: {exc!r}", Fmi2Status.error)
            return False
