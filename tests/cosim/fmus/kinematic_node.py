"""Test FMU: a kinematically driven node (flow in, flow out), e.g. a mesh node moved by a body.

Input imposed velocity v_in [m/s]; outputs the node velocity v [m/s] (= v_in) and position x [m].
Bonded to another flow source it makes a system with derivative causality (used to test refusal).
"""
from pythonfmu import Fmi2Causality, Fmi2Initial

from fmi_units import UnitReal, UnitSlave


class KinematicNode(UnitSlave):
    description = "node driven by an imposed velocity"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v_in = 0.0
        self.x = 0.0
        self.register_variable(UnitReal("v_in", "m/s", description="imposed velocity [m/s]",
                                        causality=Fmi2Causality.input))
        out = dict(causality=Fmi2Causality.output, initial=Fmi2Initial.exact)
        self.register_variable(UnitReal("v", "m/s", description="node velocity [m/s]",
                                        getter=lambda: self.v_in, **out))
        self.register_variable(UnitReal("x", "m", description="node position [m]", **out))

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.x += self.v_in * step_size
        return True
