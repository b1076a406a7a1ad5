"""Interface-Jacobian coupling, after Sadjina et al.'s *Interface Jacobian-based Co-Simulation* (IJCSA): each
macro step solves the coupling linearised about a predictor, with the interface Jacobian of every FMU over
the step, at a fixed macro step or under the energy algorithm's error control.

The coupling is the fixed point u = G(u) of :class:`Iterative` (the inputs u held over the step; G gives, from
the outputs at the step's start and end, what the inputs should have been: their trapezoidal mean on power
bonds, or the end values). Its Jacobian dG/du is block-structured: an input depends on the outputs of the FMU
it comes from, and those on that FMU's own inputs only. Each block is obtained from the FMU itself, by finite
differences over the step through the FMU state (save, a step with one input perturbed, restore): FMI 2.0's
``fmi2GetDirectionalDerivative`` gives the partial derivatives at a communication point only (direct
feedthrough), not the derivative of the step's end outputs that the stiff contact needs, so every FMU must
support ``fmi2GetFMUstate``/``fmi2SetFMUstate``; the algorithm refuses, naming them, the FMUs that do not.

Per step: the predictor G(u0) (u0 the previous step's inputs); unless it is within tolerance already, the
Jacobian J (one perturbed step per input of each FMU, every ``jacobian_interval`` steps and for a step of
another length; reused between), then
Newton steps u <- u + (I - J)^-1 (G(u) - u), each a step of every FMU from the saved states with the new u,
until |G(u) - u| is within tolerance. For a linear system
the first Newton step solves the coupling to round-off, so the step has the accuracy of the converged
:class:`Iterative` (second order with ``trapezoidal``) at the cost of 2 + (inputs) FMU steps, and its
stability: no explicit coupling limit on the macro step.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import ClassVar, Optional

import numpy as np

from .base import check_positive
from .coupling import NS_PER_S
from .energy import EnergyConfig, EnergyStepControl
from .iterative import Iterative, check_coupling_settings

__all__ = ["InterfaceJacobian", "InterfaceJacobianConfig"]

_log = logging.getLogger("cosim.algorithms.interface_jacobian")


@dataclass(frozen=True)
class InterfaceJacobianConfig:
    """Interface-Jacobian master.

    step_size : float — macro step [s]
    coupling : str — ``"trapezoidal"`` (second order, energy-conserving on bonds) or ``"end"``, as
        :class:`IterativeConfig`
    jacobian_interval : int — steps between two computations of the interface Jacobian (1: every step)
    perturbation : float — relative size of the finite-difference perturbation of each input, applied as
        perturbation * max(|u|, 1) in the input's units [-]
    abs_tolerance : float — convergence tolerance on |G(u) - u|, in the inputs' own units
    rel_tolerance : float — relative convergence tolerance [-]
    max_iterations : int — Newton steps per macro step; a step not converged by then is accepted and counted
    mean_signals : tuple[str, ...] — inputs outside the power bonds held at their source's trapezoidal mean,
        as :class:`IterativeConfig`
    energy : EnergyConfig | None — None: fixed steps of ``step_size``; else each step's length is chosen, and a
        step redone, by the energy algorithm's error control on the bonds' energy residual of the solved step
        (:class:`EnergyStepControl`: its bounds, tolerances, PI gains, rejection and ``quantize``, with
        ``step_size`` as the first step). A Jacobian is computed for every new step length, so ``quantize``
        (a few step lengths) lets ``jacobian_interval`` reuse it
    """

    step_size: float
    coupling: str = "trapezoidal"
    jacobian_interval: int = 1
    perturbation: float = 1e-7
    abs_tolerance: float = 1e-9
    rel_tolerance: float = 1e-7
    max_iterations: int = 20
    mean_signals: tuple[str, ...] = ()
    energy: Optional[EnergyConfig] = None
    name: ClassVar[str] = "interface-jacobian"

    def __post_init__(self):
        check_positive("step_size", self.step_size)
        check_coupling_settings(self)
        if isinstance(self.jacobian_interval, bool) or not isinstance(self.jacobian_interval, int) \
                or self.jacobian_interval < 1:
            raise ValueError(f"jacobian_interval must be an integer >= 1, got {self.jacobian_interval!r}")
        if not 0 < self.perturbation <= 1e-2:
            raise ValueError(f"perturbation must be in (0, 0.01], got {self.perturbation}")
        if self.energy is not None:
            if not isinstance(self.energy, EnergyConfig):
                raise ValueError(f"energy must be an EnergyConfig or None, got {type(self.energy).__name__}")
            object.__setattr__(self, "energy", replace(self.energy, step_size=self.step_size))  # bounds checked


class InterfaceJacobian(Iterative):
    """Newton's method on the coupling u = G(u) of :class:`Iterative`, with the FMUs' step Jacobians."""

    config_type = InterfaceJacobianConfig

    def start(self, start_ns: int) -> None:
        super().start(start_ns)
        self.control = None if self.config.energy is None else EnergyStepControl(self.config.energy, self.c, self.log)
        self.steps = 0
        self.inverse = None                     # (I - J)^-1, reused for jacobian_interval steps of one length
        self.jacobian_step = 0                  # that length [ns]
        # the u-indices fed by each instance's outputs: the rows of J its inputs' columns touch
        owner = np.empty(len(self.c.y), np.intp)
        for i, outputs in enumerate(self.c.out_slices):
            owner[outputs] = i
        self.fed_by = [np.flatnonzero(owner[self.c.src] == i) for i in range(len(self.c.instances))]

    def _jacobian(self, states: list, u0: np.ndarray, g0: np.ndarray, t_ns: int, h_ns: int) -> np.ndarray:
        """dG/du at u0 by one-sided differences: per instance and input, a step from the saved state with that
        input perturbed. Leaves the instances stepped from perturbed inputs (a Newton step restores them) and
        ``y_start``, ``y_end`` as the predictor left them."""
        c, n, t = self.c, len(u0), t_ns / NS_PER_S
        jacobian = np.zeros((n, n))
        base_start, base_end = self.y_start.copy(), self.y_end.copy()
        trapezoidal = self.config.coupling == "trapezoidal"
        for i, inst in enumerate(c.instances):
            rows, outputs = self.fed_by[i], c.out_slices[i]
            for j in range(c.in_slices[i].start, c.in_slices[i].stop):
                du = self.config.perturbation * max(abs(u0[j]), 1.0)
                u = u0.copy()
                u[j] += du
                inst.set_state(states[i], t)
                c.set_inputs(i, u)
                if trapezoidal:
                    c.get_outputs(i, self.y_start)
                c.do_step(i, t_ns, h_ns)
                c.get_outputs(i, self.y_end)
                jacobian[rows, j] = (self._coupled()[rows] - g0[rows]) / du
                self.y_start[outputs], self.y_end[outputs] = base_start[outputs], base_end[outputs]
        return jacobian

    def _solve(self, states: list, t_ns: int, h_ns: int) -> tuple[np.ndarray, int]:
        """The step from ``t_ns`` over ``h_ns``, from the saved ``states``: the inputs u that solve the coupling,
        and the Newton steps taken; the instances are left stepped with u (their outputs in ``y_start``,
        ``y_end``)."""
        c, cfg = self.c, self.config
        u = self.u_prev.copy()
        # a new Jacobian this step: every jacobian_interval steps, and for a step of another length (one cut short
        # at an output time, or another the energy control chose), whose Jacobian differs
        due = self.inverse is None or self.steps % cfg.jacobian_interval == 0 or h_ns != self.jacobian_step
        iteration = 0
        g = self._evaluate(u, t_ns, h_ns)
        while True:
            r = g - u
            if np.all(np.abs(r) <= cfg.abs_tolerance + cfg.rel_tolerance * np.abs(g)):
                return u, iteration
            if iteration == cfg.max_iterations:
                if not self.log.unconverged:
                    _log.warning("interface not converged in %d Newton steps at t = %.9g s (|r| = %.3g); "
                                 "accepting the step", iteration, t_ns * 1e-9, np.max(np.abs(r)))
                self.log.unconverged += 1
                return u, iteration
            if due:
                self.inverse = _inverse(np.eye(len(u)) - self._jacobian(states, u, g, t_ns, h_ns))
                self.jacobian_step, due = h_ns, False
            iteration += 1
            u = u + self.inverse @ r
            c.restore(states, t_ns)
            g = self._evaluate(u, t_ns, h_ns)

    def step(self, t_ns: int, limit_ns: int) -> int:
        c, cfg, control = self.c, self.config, self.control
        trapezoidal = cfg.coupling == "trapezoidal"
        while True:
            if control is None:
                planned = h_ns = self.grid_step(t_ns, limit_ns)
            else:
                planned = control.quantized(control.h)
                h_ns = min(planned, limit_ns)
            states, y0 = c.save(), c.y.copy()
            try:
                u, iteration = self._solve(states, t_ns, h_ns)
                y_start = self.y_start if trapezoidal else y0
                eps = None if control is None else control.judge(t_ns, h_ns, u, y_start, self.y_end)
                if control is not None and eps is None:      # rejected: redone with the step it set
                    c.restore(states, t_ns)
                    continue
            finally:
                c.free(states)
            self.steps += 1
            c.y[:] = self.y_end
            c.u[:] = u
            self.u_prev = u
            self.log.accept(t_ns, h_ns, u, y_start, c.y, iterations=iteration + 1)
            if control is not None:
                control.accepted(h_ns, planned, eps)
            return h_ns


def _inverse(matrix: np.ndarray) -> np.ndarray:
    """matrix^-1 (I - dG/du, one row per coupled input; its scales differ by many decades, as the inputs' units
    do, so no condition number is judged here); ValueError where it is singular or not finite."""
    try:
        inverse = np.linalg.inv(matrix)
    except np.linalg.LinAlgError:
        raise ValueError("the linearised coupling I - dG/du is singular: the interface-Jacobian step cannot "
                         "solve it") from None
    if not np.all(np.isfinite(inverse)):
        raise ValueError("the linearised coupling I - dG/du has no finite inverse: the interface-Jacobian step "
                         "cannot solve it")
    return inverse
