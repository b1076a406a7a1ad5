"""Gauss-Seidel (sequential) fixed-step master with a stated order."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .base import FixedStepAlgorithm, check_positive

__all__ = ["GaussSeidel", "GaussSeidelConfig"]


@dataclass(frozen=True)
class GaussSeidelConfig:
    """Gauss-Seidel master: ``step_size`` [s]; ``order`` — all instance names, in stepping order
    (None: system order)."""

    step_size: float
    order: tuple[str, ...] | None = None
    name: ClassVar[str] = "gauss-seidel"

    def __post_init__(self):
        check_positive("step_size", self.step_size)
        if self.order is not None:
            object.__setattr__(self, "order", tuple(self.order))


class GaussSeidel(FixedStepAlgorithm):
    """FMUs step one after another; each gets inputs from the latest outputs, so an FMU stepped later in
    the order sees the end-of-step outputs of those stepped before it (inputs still held over the step)."""

    config_type = GaussSeidelConfig

    def start(self, start_ns: int) -> None:
        super().start(start_ns)
        names = self.c.names
        order = self.config.order or tuple(names)
        if sorted(order) != sorted(names):
            raise ValueError(f"order must list every instance exactly once ({', '.join(names)}), got {order}")
        self.order = [names.index(n) for n in order]

    def step(self, t_ns: int, limit_ns: int) -> int:
        c = self.c
        h_ns = self.grid_step(t_ns, limit_ns)
        y0 = c.y.copy()
        for i in self.order:
            s = c.in_slices[i]
            c.u[s] = c.y[c.src[s]]  # latest outputs, including this step's of the FMUs before i
            c.set_inputs(i)
            c.do_step(i, t_ns, h_ns)
            c.get_outputs(i)
        self.log.accept(t_ns, h_ns, c.u, y0, c.y)
        return h_ns
