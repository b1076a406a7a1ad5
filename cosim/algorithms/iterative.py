"""Iterative (strong-coupling) fixed-step master: each macro step is redone from the saved FMU states until
the coupling converges, with fixed-point relaxation or the IQN-ILS quasi-Newton method (Degroote et al.
2009, "Performance of a new partitioned procedure versus a monolithic procedure in fluid-structure
interaction", Comput. Struct. 87).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..system import VariableRef
from .base import FixedStepAlgorithm, check_positive
from .coupling import Coupling

__all__ = ["Iterative", "IterativeConfig"]

_log = logging.getLogger("cosim.algorithms.iterative")


@dataclass(frozen=True)
class IterativeConfig:
    """Iterative master.

    step_size : float — macro step [s]
    method : str — ``"iqn-ils"`` (interface quasi-Newton, least-squares inverse Jacobian) or ``"relaxation"``
    relaxation : float — fixed-point relaxation factor in (0, 1] (IQN-ILS uses it for its first update) [-]
    coupling : str — value each input is held at over the step: ``"trapezoidal"``, the mean of its source
        output at the step start (read after the inputs are set) and at the step end — energy-conserving
        for outputs linear over the step; or ``"end"``, the source output at the step end (implicit Euler)
    abs_tolerance : float — convergence tolerance on |G(u) - u|, in the inputs' own units
    rel_tolerance : float — relative convergence tolerance [-]
    max_iterations : int — iterations per step; a step not converged by then is accepted and counted
    mean_signals : tuple[str, ...] — inputs outside the power bonds (``"instance.variable"``) held, like the
        bonds' inputs, at the trapezoidal mean of their source over the step (``trapezoidal`` only); the
        others keep their source's step-start value. For a signal an FMU reads as the value over the step (a
        controller's measured position), not as the start of a motion it extrapolates itself (a pose with its
        twist)
    """

    step_size: float
    method: str = "iqn-ils"
    relaxation: float = 0.5
    coupling: str = "trapezoidal"
    abs_tolerance: float = 1e-12
    rel_tolerance: float = 1e-10
    max_iterations: int = 50
    mean_signals: tuple[str, ...] = ()
    name: ClassVar[str] = "iterative"

    def __post_init__(self):
        check_positive("step_size", self.step_size)
        if self.method not in ("iqn-ils", "relaxation"):
            raise ValueError(f"method must be 'iqn-ils' or 'relaxation', got {self.method!r}")
        if not 0 < self.relaxation <= 1:
            raise ValueError(f"relaxation must be in (0, 1], got {self.relaxation}")
        check_coupling_settings(self)


def check_coupling_settings(config) -> None:
    """ValueError naming the setting and its range, for the settings an iterative master's config shares:
    ``coupling``, ``abs_tolerance``, ``rel_tolerance``, ``max_iterations`` and ``mean_signals``."""
    if config.coupling not in ("trapezoidal", "end"):
        raise ValueError(f"coupling must be 'trapezoidal' or 'end', got {config.coupling!r}")
    tolerances = (config.abs_tolerance, config.rel_tolerance)
    if not all(isinstance(t, (int, float)) and math.isfinite(t) and t >= 0 for t in tolerances):
        raise ValueError(f"abs_tolerance and rel_tolerance must be finite and >= 0, got "
                         f"{config.abs_tolerance!r}, {config.rel_tolerance!r}")
    if isinstance(config.max_iterations, bool) or not isinstance(config.max_iterations, int) \
            or config.max_iterations < 1:
        raise ValueError(f"max_iterations must be an integer >= 1, got {config.max_iterations!r}")
    names = config.mean_signals
    if not isinstance(names, (tuple, list)) or not all(isinstance(n, str) for n in names):
        raise ValueError(f"mean_signals must be a tuple of input names (instance.variable), got "
                         f"{config.mean_signals!r}")


def mean_signal_indices(coupling: Coupling, names: tuple[str, ...]) -> list[int]:
    """The u-indices of the connected inputs ``names`` (``"instance.variable"``); ValueError naming those that
    are not connected inputs."""
    indices = {name: coupling.u_index.get(VariableRef(*name.partition(".")[::2])) for name in names}
    unknown = [name for name, index in indices.items() if index is None]
    if unknown:
        raise ValueError(f"mean_signals must name connected inputs as instance.variable; not connected inputs: "
                         f"{', '.join(unknown)}")
    return list(indices.values())


class Iterative(FixedStepAlgorithm):
    """Fixed-point iteration of the macro step on the held inputs u.

    One evaluation G(u): restore all FMU states to t_k, set inputs u, read outputs y_start, step over h,
    read outputs y_end; G(u) = (y_start + y_end)[src] / 2 for the inputs on power bonds and y_start[src] for
    the other signals (``trapezoidal``), or y_end[src] for all (``end``).
    Iterate until |G(u) - u| <= abs_tolerance + rel_tolerance |G(u)| for every input; the state reached
    with the last u is kept. The first guess is the previous step's converged u (the initialization
    outputs for the first step). IQN-ILS: with residuals r = G(u) - u and the differences V of r and W of
    G over this step's iterations, u <- G(u) + W a, a = argmin |V a + r|.
    """

    config_type = IterativeConfig

    def start(self, start_ns: int) -> None:
        super().start(start_ns)
        self.c.require_states(self.config.name)
        self.u_prev = self.c.u.copy()
        self.y_start = np.zeros_like(self.c.y)
        self.y_end = np.zeros_like(self.c.y)
        # inputs on power bonds take the trapezoidal mean; the other signals (quasi-port displacements)
        # keep their step-start value, as in the non-iterative algorithms
        self.on_bond = np.zeros(len(self.c.u), bool)
        self.on_bond[self.c.e_in] = True
        self.on_bond[self.c.f_in] = True
        self.on_bond[mean_signal_indices(self.c, self.config.mean_signals)] = True

    def _evaluate(self, u: np.ndarray, t_ns: int, h_ns: int) -> np.ndarray:
        c, trapezoidal = self.c, self.config.coupling == "trapezoidal"
        for i in range(len(c.instances)):
            c.set_inputs(i, u)
            if trapezoidal:
                c.get_outputs(i, self.y_start)
            c.do_step(i, t_ns, h_ns)
            c.get_outputs(i, self.y_end)
        return self._coupled()

    def _coupled(self) -> np.ndarray:
        """G: the inputs the outputs in ``y_start`` and ``y_end`` call for (class docstring)."""
        c = self.c
        if self.config.coupling != "trapezoidal":
            return self.y_end[c.src]
        start = self.y_start[c.src]
        return np.where(self.on_bond, 0.5 * (start + self.y_end[c.src]), start)

    def step(self, t_ns: int, limit_ns: int) -> int:
        c, cfg = self.c, self.config
        h_ns = self.grid_step(t_ns, limit_ns)
        states, y0 = c.save(), c.y.copy()
        u = self.u_prev.copy()
        dr: list[np.ndarray] = []
        dg: list[np.ndarray] = []
        r_old = g_old = None
        try:
            for iteration in range(1, cfg.max_iterations + 1):
                if iteration > 1:
                    c.restore(states, t_ns)
                g = self._evaluate(u, t_ns, h_ns)
                r = g - u
                if np.all(np.abs(r) <= cfg.abs_tolerance + cfg.rel_tolerance * np.abs(g)):
                    break
                if iteration == cfg.max_iterations:
                    if not self.log.unconverged:
                        _log.warning("coupling not converged in %d iterations at t = %.9g s (|r| = %.3g); "
                                     "accepting the step", iteration, t_ns * 1e-9, np.max(np.abs(r)))
                    self.log.unconverged += 1
                    break
                if cfg.method == "relaxation" or r_old is None:
                    u_next = u + cfg.relaxation * r
                else:
                    dr.append(r - r_old)
                    dg.append(g - g_old)
                    if len(dr) > len(u):
                        del dr[0], dg[0]
                    a = np.linalg.lstsq(np.column_stack(dr), -r, rcond=None)[0]
                    u_next = g + np.column_stack(dg) @ a
                r_old, g_old, u = r, g, u_next
        finally:
            c.free(states)
        c.y[:] = self.y_end
        c.u[:] = u
        self.u_prev = u
        y_start = self.y_start if cfg.coupling == "trapezoidal" else y0
        self.log.accept(t_ns, h_ns, u, y_start, c.y, iterations=iteration)
        return h_ns
