"""Jacobi (parallel) fixed-step master, with libcosim's fixed_step_algorithm semantics."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .base import FixedStepAlgorithm, check_positive

__all__ = ["Jacobi", "JacobiConfig"]


@dataclass(frozen=True)
class JacobiConfig:
    """Jacobi master: ``step_size`` [s], macro step; inputs held constant over the step."""

    step_size: float
    name: ClassVar[str] = "jacobi"

    def __post_init__(self):
        check_positive("step_size", self.step_size)


class Jacobi(FixedStepAlgorithm):
    """All FMUs step in parallel from the outputs of the previous communication point.

    As libcosim's ``fixed_step_algorithm`` (decimation factor 1): the outputs read after the previous step
    (after initialization for the first) are transferred to all connected inputs; then each FMU in turn
    gets its inputs set, steps over h and has its outputs read. No FMU sees another's output of the same step.
    """

    config_type = JacobiConfig

    def step(self, t_ns: int, limit_ns: int) -> int:
        c = self.c
        h_ns = self.grid_step(t_ns, limit_ns)
        u, y0 = c.gather(), c.y.copy()
        for i in range(len(c.instances)):
            c.set_inputs(i)
            c.do_step(i, t_ns, h_ns)
            c.get_outputs(i)
        self.log.accept(t_ns, h_ns, u, y0, c.y)
        return h_ns
