"""The runtime network the algorithms step: FMU instances, the coupled-output vector, the input map, bonds.

All coupled outputs live in one float64 vector ``y`` (each instance owns a contiguous slice), all connected
inputs in ``u``; ``u = y[src]`` is one numpy gather. Time is integer nanoseconds, converted to seconds as
libcosim does (``t = t_ns / 1e9``, ``h = (t_ns + h_ns) / 1e9 - t``) so a master and libcosim hand an FMU
bit-identical times.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ..fmu import FmuInstance
from ..system import System, VariableRef

__all__ = ["NS_PER_S", "Coupling", "to_ns"]

NS_PER_S = 1_000_000_000


def to_ns(seconds: float) -> int:
    """Seconds -> integer nanoseconds (rounded)."""
    return int(round(seconds * NS_PER_S))


class Coupling:
    """Instances of a validated ``system`` and the index maps between their outputs and inputs.

    Attributes
    ----------
    names : list[str] — instance names, in system order (index ``i`` below)
    y : ndarray — all coupled outputs (the latest values read from the FMUs)
    u : ndarray — all connected inputs (the values last gathered from ``y``)
    src : ndarray[int] — ``u = y[src]``
    bond_names : list[str]; e_out, f_out : y-indices of each bond's effort / flow output;
    e_in, f_in : u-indices where the effort arrives (flow side) / the flow arrives (effort side)
    """

    def __init__(self, system: System, instances: Mapping[str, FmuInstance]):
        self.names = list(system.components)
        self.instances = [instances[n] for n in self.names]
        index = {n: i for i, n in enumerate(self.names)}
        outs: list[list[str]] = [[] for _ in self.names]
        ins: list[list[str]] = [[] for _ in self.names]
        for c in system.connections:
            out = outs[index[c.source.instance]]
            if c.source.variable not in out:
                out.append(c.source.variable)
            ins[index[c.target.instance]].append(c.target.variable)

        self.y_index: dict[VariableRef, int] = {}
        self.out_slices, self.out_refs = self._layout(outs, self.y_index)
        self.u_index: dict[VariableRef, int] = {}
        self.in_slices, self.in_refs = self._layout(ins, self.u_index)
        source_of = {c.target: c.source for c in system.connections}
        self.src = np.array([self.y_index[source_of[ref]] for ref in self.u_index], dtype=np.intp)
        self.y = np.zeros(len(self.y_index))
        self.u = np.zeros(len(self.u_index))

        bonds = list(system.bonds.values())
        self.bond_names = [b.name for b in bonds]
        self.e_out = np.array([self.y_index[b.effort.source] for b in bonds], dtype=np.intp)
        self.f_out = np.array([self.y_index[b.flow.source] for b in bonds], dtype=np.intp)
        self.e_in = np.array([self.u_index[b.effort.target] for b in bonds], dtype=np.intp)
        self.f_in = np.array([self.u_index[b.flow.target] for b in bonds], dtype=np.intp)

    def _layout(self, variables: list[list[str]], index: dict) -> tuple[list[slice], list]:
        slices, refs, offset = [], [], 0
        for name, inst, names in zip(self.names, self.instances, variables):
            slices.append(slice(offset, offset + len(names)))
            refs.append(inst.real_refs(names))
            for v in names:
                index[VariableRef(name, v)] = offset
                offset += 1
        return slices, refs

    # -- transfer and stepping ----------------------------------------------------------------------------
    def gather(self, y: np.ndarray | None = None) -> np.ndarray:
        """``u = y[src]`` (from ``self.y`` by default); returns ``self.u``."""
        np.take(self.y if y is None else y, self.src, out=self.u)
        return self.u

    def set_inputs(self, i: int, u: np.ndarray | None = None) -> None:
        """Send instance ``i`` its inputs from ``u`` (``self.u`` by default)."""
        self.instances[i].set_real(self.in_refs[i], (self.u if u is None else u)[self.in_slices[i]])

    def get_outputs(self, i: int, y: np.ndarray | None = None) -> None:
        """Read instance ``i``'s coupled outputs into ``y`` (``self.y`` by default)."""
        (self.y if y is None else y)[self.out_slices[i]] = self.instances[i].get(self.out_refs[i])

    def do_step(self, i: int, t_ns: int, h_ns: int) -> None:
        """fmi2DoStep of instance ``i`` from ``t_ns`` over ``h_ns`` [ns]."""
        t = t_ns / NS_PER_S
        self.instances[i].do_step(t, (t_ns + h_ns) / NS_PER_S - t)

    def initialize(self, start_ns: int, stop_ns: int | None) -> None:
        """Initialize all instances with libcosim's fixed-step semantics.

        setupExperiment + enterInitializationMode for all; then N passes (N = number of instances), each
        pass setting the inputs transferred by the previous pass (none in the first) and reading all outputs;
        then set the last transferred inputs, exitInitializationMode, read all outputs. ``y`` then holds
        the outputs at the start time and ``u = y[src]`` is what the first step sets.
        """
        start = start_ns / NS_PER_S
        stop = None if stop_ns is None else stop_ns / NS_PER_S
        for inst in self.instances:
            inst.setup_experiment(start, stop)
            inst.enter_initialization_mode()
        for k in range(len(self.instances)):
            if k:
                self.gather()
            for i in range(len(self.instances)):
                if k:
                    self.set_inputs(i)
                self.get_outputs(i)
        self.gather()
        for i, inst in enumerate(self.instances):
            self.set_inputs(i)
            inst.exit_initialization_mode()
            self.get_outputs(i)
        self.gather()

    # -- FMU states ---------------------------------------------------------------------------------------
    def require_states(self, algorithm: str) -> None:
        """ValueError naming the instances that cannot save/restore their state."""
        missing = [inst.name for inst in self.instances if not inst.can_handle_state]
        if missing:
            raise ValueError(f"algorithm '{algorithm}' needs fmi2GetFMUstate/fmi2SetFMUstate "
                             f"(canGetAndSetFMUstate); not supported by: {', '.join(missing)}")

    def save(self) -> list:
        """Snapshot of every instance's state (free with :meth:`free`)."""
        return [inst.get_state() for inst in self.instances]

    def restore(self, states: Sequence, t_ns: int) -> None:
        """Restore the snapshot ``states`` taken at time ``t_ns``."""
        for inst, state in zip(self.instances, states):
            inst.set_state(state, t_ns / NS_PER_S)

    def free(self, states: Sequence) -> None:
        for inst, state in zip(self.instances, states):
            inst.free_state(state)

    # -- power bonds --------------------------------------------------------------------------------------
    def bond_powers(self, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-bond power seen by each side with inputs ``u`` held and outputs ``y`` [W].

        Effort side: its effort output times the flow it received, ``y[e_out] * u[f_in]``; flow side:
        ``y[f_out] * u[e_in]``. With ``u`` from t_k and ``y`` at t_k+1 these are ECCO's powers.
        """
        return y[self.e_out] * u[self.f_in], y[self.f_out] * u[self.e_in]
