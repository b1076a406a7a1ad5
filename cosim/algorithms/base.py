"""Base class of the master algorithms and the log of accepted / rejected macro steps."""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .coupling import NS_PER_S, Coupling, to_ns

__all__ = ["Algorithm", "FixedStepAlgorithm", "RejectedStep", "StepLog", "check_positive"]


def check_positive(name: str, value: float, unit: str = "s") -> None:
    """ValueError unless ``value`` is finite and > 0 (message names the parameter, its range and unit)."""
    unit = f" {unit}" if unit else ""
    if not value > 0:
        raise ValueError(f"{name} must be > 0{unit}, got {value}")
    if value == float("inf"):
        raise ValueError(f"{name} must be finite and > 0{unit}, got {value}")


@dataclass(frozen=True)
class RejectedStep:
    """A macro step that was computed, rejected and redone from the saved FMU states.

    time : float — step start [s]; step_size : float — rejected step [s];
    error : float — normalised energy residual of the step (> 1 means above tolerance) [-];
    created : float — energy the step's bonds created (:attr:`StepLog.created` of the step) [J];
    reason : str — ``"residual"`` (error above 1) or ``"created"`` (the bonds created energy beyond the
        tolerance, whatever the residual)
    """

    time: float
    step_size: float
    error: float
    created: float = 0.0
    reason: str = "residual"


class StepLog:
    """Accumulates per-step statistics: accepted step times/sizes, iterations, rejections, bond energies.

    Per bond and accepted step of length h, with u the inputs held over the step and y0 / y1 the coupled
    outputs at its start / end (:meth:`Coupling.bond_powers`):

    - ``energy_effort += h u_flow (e0 + e1) / 2`` and ``energy_flow += h u_effort (f0 + f1) / 2`` [J] — the
      energy each side exchanged, trapezoidal in its own output (exact for outputs linear over the step);
    - ``residual += h |e1 u_flow - f1 u_effort|`` [J] — ECCO's energy residual (what ``energy`` controls);
    - ``throughput += max(|dE_effort|, |dE_flow|)`` [J] — the energy the bond carried, the larger of the two
      sides' accounts of the step, whatever its direction.

    ``created = energy_flow - energy_effort`` [J] is the energy the coupling created on each bond: what the flow
    side received beyond what the effort side delivered (both sides count power from the effort side to the
    flow side); negative where the coupling lost energy.
    """

    def __init__(self, coupling: Coupling):
        n = len(coupling.bond_names)
        self._n = n
        self._y = np.concatenate([coupling.e_out, coupling.f_out])  # outputs: efforts, then flows
        self._u = np.concatenate([coupling.f_in, coupling.e_in])    # the inputs they multiply
        self._energy = np.zeros(2 * n)
        self.residual = np.zeros(n)
        self.throughput = np.zeros(n)
        self.times: list[int] = []
        self.sizes: list[int] = []
        self.iterations: list[int] = []
        self.rejected: list[RejectedStep] = []
        self.unconverged = 0

    @property
    def energy_effort(self) -> np.ndarray:
        return self._energy[: self._n]

    @property
    def energy_flow(self) -> np.ndarray:
        return self._energy[self._n:]

    @property
    def created(self) -> np.ndarray:
        """Energy created by the coupling on each bond so far [J] (class docstring)."""
        return self.energy_flow - self.energy_effort

    def step_energies(self, h_ns: int, u: np.ndarray, y0: np.ndarray, y1: np.ndarray) -> np.ndarray:
        """Each side's account of one step [J]: (dE_effort per bond, then dE_flow per bond)."""
        held = u[self._u]
        return (0.5 * h_ns / NS_PER_S) * (y1[self._y] * held + y0[self._y] * held)

    def accept(self, t_ns: int, h_ns: int, u: np.ndarray, y0: np.ndarray, y1: np.ndarray,
               iterations: int = 1) -> None:
        """Record an accepted step from ``t_ns`` over ``h_ns`` with held inputs ``u``, outputs ``y0 -> y1``."""
        if self._n:
            h = h_ns / NS_PER_S
            held = u[self._u]
            p1 = y1[self._y] * held
            step = (0.5 * h) * (p1 + y0[self._y] * held)
            self._energy += step
            self.residual += h * np.abs(p1[: self._n] - p1[self._n:])
            self.throughput += np.maximum(np.abs(step[: self._n]), np.abs(step[self._n:]))
        self.times.append(t_ns)
        self.sizes.append(h_ns)
        self.iterations.append(iterations)

    def reject(self, t_ns: int, h_ns: int, error: float, created: float = 0.0, reason: str = "residual") -> None:
        self.rejected.append(RejectedStep(t_ns / NS_PER_S, h_ns / NS_PER_S, float(error), float(created), reason))


class Algorithm(ABC):
    """A master algorithm: advances the coupled FMUs by one accepted macro step per :meth:`step` call.

    Subclasses set ``config_type`` (their config dataclass) and implement :meth:`step`.
    """

    config_type: ClassVar[type]

    def __init__(self, config: Any, coupling: Coupling, log: StepLog):
        if not isinstance(config, self.config_type):
            raise TypeError(f"{type(self).__name__} needs a {self.config_type.__name__}, got {type(config).__name__}")
        self.config = config
        self.c = coupling
        self.log = log
        self.start_ns = 0

    def start(self, start_ns: int) -> None:
        """Called once after initialization, with the start time [ns]."""
        self.start_ns = start_ns

    @abstractmethod
    def step(self, t_ns: int, limit_ns: int) -> int:
        """Advance from ``t_ns`` by one accepted step of at most ``limit_ns`` (> 0); return its length [ns]."""

    def close(self) -> None:
        """Release resources (saved FMU states)."""


class FixedStepAlgorithm(Algorithm):
    """Steps on the grid start + k h (``config.step_size`` = h [s]); a step is cut short only where an
    output time falls between two grid points, and the grid resumes after it."""

    def start(self, start_ns: int) -> None:
        super().start(start_ns)
        self.h_ns = to_ns(self.config.step_size)
        if self.h_ns <= 0:
            raise ValueError(f"step_size must be >= 1 ns, got {self.config.step_size} s")

    def grid_step(self, t_ns: int, limit_ns: int) -> int:
        """Length of the step from ``t_ns`` to the next grid point, at most ``limit_ns`` [ns]."""
        k = (t_ns - self.start_ns) // self.h_ns + 1
        return min(self.start_ns + k * self.h_ns - t_ns, limit_ns)
