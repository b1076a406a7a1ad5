"""Energy-conservation-based adaptive master: libcosim's ECCO step control plus step rejection.

Sadjina et al. 2017, "Energy conservation and power bonds in co-simulations: non-iterative adaptive step
size control and error estimation", and Sadjina & Pedersen 2020. Over a macro step t_k -> t_k+1 with
inputs u held at their t_k values, the two sides of a power bond see the powers

    P_effort = y_effort(t_k+1) * u_effort(t_k),    P_flow = y_flow(t_k+1) * u_flow(t_k)   [W]

(the effort side outputs the effort and receives the flow, the flow side the reverse). The bond's energy
residual is dE = h |P_effort - P_flow| [J], its energy level E = h max(|P_effort|, |P_flow|) [J], and the
step error is the RMS over bonds of dE / (abs_tolerance + rel_tolerance E).

The residual is blind to its sign, so a step is also checked for the energy its bonds create: what the flow
sides received beyond what the effort sides delivered, each side's trapezoidal account of the step
(:class:`cosim.algorithms.StepLog`), summed over the bonds. A step that creates more than the bonds'
tolerances allow (the sum over bonds of abs_tolerance + rel_tolerance max(|dE_effort|, |dE_flow|)) is
rejected, whatever its residual says.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .base import Algorithm, StepLog, check_positive
from .coupling import NS_PER_S, Coupling, to_ns

__all__ = ["EnergyConfig", "EnergyConserving", "EnergyStepControl"]


@dataclass(frozen=True)
class EnergyConfig:
    """Parameters of the energy-residual step control (defaults as in libcosim's ECCO tests).

    step_size : float — initial macro step [s]
    min_step_size, max_step_size : float — step bounds [s]
    abs_tolerance : float — absolute energy-residual tolerance per bond and step [J]
    rel_tolerance : float — relative tolerance on the bond's energy level [-]
    safety_factor : float — in (0, 1] [-]
    min_change_rate, max_change_rate : float — bounds of the step-size ratio per accepted step [-]
    p_gain, i_gain : float — PI-controller exponents [-]
    reject : bool — redo a step whose error exceeds 1 from the saved FMU states (needs canGetAndSetFMUstate)
    reject_created : bool — with ``reject``, also redo a step whose bonds create more energy than their
        tolerances allow, whatever its error (module docstring)
    quantize : int — 0: off; n > 0: take each step rounded down to step_size * 2^(k/n) (k an integer, n
        levels per octave), the controller keeping its continuous step: an FMU that factorises its implicit
        solver per step size (the SoftLayer FMU) then sees a few distinct steps instead of a new one at
        every macro step, for up to 2^(1/n) times more steps
    order : tuple[str, ...] | None — None: Jacobi steps (as ECCO); else the instance names in the order of a
        Gauss-Seidel sweep, each FMU reading the latest outputs; the residual then uses the inputs applied
    """

    step_size: float = 1e-3
    min_step_size: float = 1e-6
    max_step_size: float = 1e-1
    abs_tolerance: float = 1e-4
    rel_tolerance: float = 1e-4
    safety_factor: float = 0.8
    min_change_rate: float = 0.2
    max_change_rate: float = 1.5
    p_gain: float = 0.2
    i_gain: float = 0.15
    reject: bool = True
    reject_created: bool = True
    quantize: int = 0
    order: tuple | None = None
    name: ClassVar[str] = "energy"

    def __post_init__(self):
        if self.order is not None:
            object.__setattr__(self, "order", tuple(self.order))
        check_positive("min_step_size", self.min_step_size)
        check_positive("max_step_size", self.max_step_size)
        if not self.min_step_size <= self.step_size <= self.max_step_size:
            raise ValueError(f"step_size must be in [min_step_size, max_step_size] = "
                             f"[{self.min_step_size}, {self.max_step_size}] s, got {self.step_size}")
        if self.abs_tolerance < 0 or self.rel_tolerance < 0 or self.abs_tolerance + self.rel_tolerance <= 0:
            raise ValueError(f"abs_tolerance [J] and rel_tolerance must be >= 0 and not both 0, got "
                             f"{self.abs_tolerance}, {self.rel_tolerance}")
        if not 0 < self.safety_factor <= 1:
            raise ValueError(f"safety_factor must be in (0, 1], got {self.safety_factor}")
        if not 0 < self.min_change_rate <= 1 <= self.max_change_rate:
            raise ValueError(f"min_change_rate must be in (0, 1] and max_change_rate >= 1, got "
                             f"{self.min_change_rate}, {self.max_change_rate}")
        if self.p_gain < 0 or self.i_gain < 0:
            raise ValueError(f"p_gain and i_gain must be >= 0, got {self.p_gain}, {self.i_gain}")
        if int(self.quantize) != self.quantize or self.quantize < 0:
            raise ValueError(f"quantize must be an integer >= 0 (levels per octave, 0: off), got {self.quantize}")


class EnergyStepControl:
    """The energy-residual step control of :class:`EnergyConserving` (also the interface-Jacobian master's,
    ``InterfaceJacobianConfig(energy=...)``): the step to take, the error of a step taken, and whether to
    keep it, on the bonds of ``coupling``; rejections and accepted steps' statistics go to ``log``."""

    def __init__(self, config: EnergyConfig, coupling: Coupling, log: StepLog):
        self.config, self.c, self.log = config, coupling, log
        self.h = to_ns(config.step_size)
        self.h_min, self.h_max = max(1, to_ns(config.min_step_size)), to_ns(config.max_step_size)
        self.prev = 0.0
        self.base_ns = self.h

    def error(self, p_effort: np.ndarray, p_flow: np.ndarray, h_ns: int) -> float:
        """Normalised energy-residual error of a step of ``h_ns`` with bond powers ``p_effort, p_flow``."""
        if not len(p_effort):
            return 0.0
        h = h_ns / NS_PER_S
        residual = h * np.abs(p_effort - p_flow)
        level = h * np.maximum(np.abs(p_effort), np.abs(p_flow))
        tolerance = np.maximum(self.config.abs_tolerance + self.config.rel_tolerance * level, 1e-300)
        eps = residual / tolerance
        return float(np.sqrt(np.mean(eps**2)))

    def created(self, h_ns: int, u: np.ndarray, y0: np.ndarray, y1: np.ndarray) -> tuple[float, float]:
        """(energy the bonds created over a step [J], what their tolerances allow [J]): held inputs ``u``,
        outputs ``y0 -> y1``, summed over the bonds (module docstring)."""
        n = len(self.c.bond_names)
        if not n:
            return 0.0, 0.0
        sides = self.log.step_energies(h_ns, u, y0, y1)
        effort, flow = sides[:n], sides[n:]
        level = np.maximum(np.abs(effort), np.abs(flow))
        cfg = self.config
        return float(np.sum(flow - effort)), float(np.sum(cfg.abs_tolerance + cfg.rel_tolerance * level))

    def quantized(self, h_ns: int) -> int:
        """The step taken for the controller's step ``h_ns`` [ns] (``quantize`` = n: the largest
        step_size * 2^(k/n) <= h_ns)."""
        n = int(self.config.quantize)
        if not n:
            return h_ns
        k = math.floor(n * math.log2(h_ns / self.base_ns) + 1e-9)
        return max(self.h_min, int(round(self.base_ns * 2.0 ** (k / n))))

    def next_step(self, h_ns: int, eps: float) -> int:
        """The controller's step after an accepted step of ``h_ns`` with error ``eps`` (PI control)."""
        cfg = self.config
        if self.prev == 0.0 or eps == 0.0:
            self.prev = eps
            return h_ns
        gain = cfg.safety_factor * eps ** -(cfg.i_gain + cfg.p_gain) * self.prev**cfg.p_gain
        self.prev = eps
        gain = min(max(gain, cfg.min_change_rate), cfg.max_change_rate)
        return min(max(int(gain * h_ns), self.h_min), self.h_max)

    def judge(self, t_ns: int, h_ns: int, u: np.ndarray, y0: np.ndarray, y1: np.ndarray) -> float | None:
        """The error of a step from ``t_ns`` over ``h_ns`` (held inputs ``u``, outputs ``y0 -> y1``), or None
        where it is to be redone (``reject``): the rejection logged and the next try's step set."""
        cfg = self.config
        p_effort, p_flow = self.c.bond_powers(u, y1)
        eps = self.error(p_effort, p_flow, h_ns)
        if cfg.reject:
            created, allowed = self.created(h_ns, u, y0, y1) if cfg.reject_created else (0.0, 0.0)
            # NaN counts as over: a step whose bonds' accounts are not finite is no step to keep
            over = cfg.reject_created and not created <= allowed
            if (eps > 1.0 or over) and h_ns > self.h_min:
                worst = eps if eps > 1.0 else created / max(allowed, 1e-300)
                worst = worst if math.isfinite(worst) else 1.0 / cfg.min_change_rate
                self.log.reject(t_ns, h_ns, eps, created, "residual" if eps > 1.0 else "created")
                factor = min(max(cfg.safety_factor / worst, cfg.min_change_rate), cfg.safety_factor)
                self.h = max(self.h_min, int(h_ns * factor))
                return None
        return eps

    def accepted(self, h_ns: int, planned: int, eps: float) -> None:
        """After an accepted step of ``h_ns`` (``planned`` by the controller; shorter: cut at an output time,
        which does not update the controller)."""
        if h_ns == planned:
            self.h = self.next_step(self.h, eps)


class EnergyConserving(Algorithm):
    """Jacobi (or Gauss-Seidel) steps with the step size chosen from the power-bond energy residual.

    After each step the error eps (module docstring) is computed. Accepted steps update the step size as
    libcosim's ECCO: ``h <- clamp(h * clamp(safety eps^-(i+p) eps_prev^p, min_rate, max_rate), h_min, h_max)``,
    unchanged while eps or eps_prev is 0. Unlike ECCO, a step with eps > 1 (and h > h_min) is rejected: all
    FMU states and outputs are restored to t_k and the step is redone with ``h * clamp(safety / eps,
    min_change_rate, safety)``. So is a step with eps <= 1 whose bonds create energy E_c beyond their
    tolerance E_tol (``reject_created``), with eps replaced by E_c / E_tol. A step at min_step_size is
    accepted whatever its error. A step cut short to land on an output time does not update the controller.
    Differences from ECCO: one normalised residual per bond combined as RMS (ECCO sums the powers of all
    bonds), and |P| instead of signed P in the energy level.
    """

    config_type = EnergyConfig

    def start(self, start_ns: int) -> None:
        super().start(start_ns)
        cfg = self.config
        self.control = EnergyStepControl(cfg, self.c, self.log)
        names = self.c.names
        self.sweep = cfg.order is not None
        if self.sweep and sorted(cfg.order) != sorted(names):
            raise ValueError(f"order must list every instance exactly once ({', '.join(names)}), got {cfg.order}")
        self.order = [names.index(n) for n in cfg.order] if self.sweep else list(range(len(names)))
        if cfg.reject:
            self.c.require_states(cfg.name)

    def step(self, t_ns: int, limit_ns: int) -> int:
        c, cfg, control = self.c, self.config, self.control
        while True:
            planned = control.quantized(control.h)
            h_ns = min(planned, limit_ns)
            y0 = c.y.copy()
            if cfg.reject:
                states = c.save()
            u = c.gather()
            for i in self.order:
                if self.sweep:                     # Gauss-Seidel: the latest outputs, this step's included
                    s = c.in_slices[i]
                    c.u[s] = c.y[c.src[s]]
                c.set_inputs(i)
                c.do_step(i, t_ns, h_ns)
                c.get_outputs(i)
            u = c.u.copy() if self.sweep else u
            eps = control.judge(t_ns, h_ns, u, y0, c.y)
            if cfg.reject:
                if eps is None:
                    c.restore(states, t_ns)
                    c.y[:] = y0
                c.free(states)
                if eps is None:
                    continue
            self.log.accept(t_ns, h_ns, u, y0, c.y)
            control.accepted(h_ns, planned, eps)
            return h_ns
