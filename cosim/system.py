"""A co-simulation system: FMU components, output->input connections and power bonds, with a causality check.

A power bond is the pair of connections that carry one effort/flow pair between two components: the
*effort side* outputs the effort (force, torque, voltage, pressure) and receives the flow; the *flow side*
outputs the flow (velocity, angular velocity, current, volume flow rate) and receives the effort. Their
product is the power exchanged [W].
"""
from __future__ import annotations

import logging
import numbers
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Union

import fmpy
import numpy as np
from fmpy.model_description import ModelDescription, ModelVariable

from .fmu import variable_unit

__all__ = [
    "CausalityError",
    "Component",
    "Connection",
    "DefaultExperiment",
    "PowerBond",
    "System",
    "SystemDefinitionError",
    "UnitMismatchError",
    "VariableRef",
    "bond_role",
    "value_type",
]

_log = logging.getLogger("cosim.system")
ParameterValue = Union[float, int, bool, str]
#: the FMI types of the values a variable of each type takes (a Real takes an Integer too: exactly)
_TAKES = {"Real": ("Real", "Integer"), "Integer": ("Integer",), "Enumeration": ("Integer",),
          "Boolean": ("Boolean",), "String": ("String",)}

#: FMU file -> ((inode, size, mtime [ns]) when it was read, its model description): each FMU of a process that
#: runs many co-simulations is parsed (17 ms for the SoftLayer's 620 variables) once, until the file changes
_PARSED: dict[Path, tuple[tuple[int, int, int], ModelDescription]] = {}


def _read_model_description(path: Path) -> ModelDescription:
    """fmpy's model description of the FMU file ``path``, parsed again only if the file changed."""
    key, stat = path.resolve(), path.stat()
    version = (stat.st_ino, stat.st_size, stat.st_mtime_ns)
    cached = _PARSED.get(key)
    if cached is None or cached[0] != version:
        cached = _PARSED[key] = version, fmpy.read_model_description(str(path))
    return cached[1]


def value_type(value) -> str | None:
    """The FMI type of a parameter value: Boolean, Integer, Real or String (None for anything else)."""
    if isinstance(value, (bool, np.bool_)):
        return "Boolean"
    if isinstance(value, numbers.Integral):
        return "Integer"
    if isinstance(value, numbers.Real):
        return "Real"
    return "String" if isinstance(value, str) else None


def _a(kind: str) -> str:
    return f"{'an' if kind[:1] in ('A', 'E', 'I', 'O', 'U') else 'a'} {kind}"


class SystemDefinitionError(ValueError):
    """The system is ill-defined: unknown component or variable, bad parameter, bad file."""


class CausalityError(SystemDefinitionError):
    """A connection or power bond has the wrong causality (e.g. input->input, flow against flow)."""


class UnitMismatchError(SystemDefinitionError):
    """The two ends of a connection carry different units."""


@dataclass(frozen=True, order=True)
class VariableRef:
    """A variable of a component: ``instance`` (no dots) and ``variable`` (may contain dots)."""

    instance: str
    variable: str

    @classmethod
    def parse(cls, ref: "str | VariableRef | tuple[str, str]") -> "VariableRef":
        """From ``"instance.variable"`` (split at the first dot), a pair, or a VariableRef."""
        if isinstance(ref, VariableRef):
            return ref
        if isinstance(ref, tuple):
            return cls(*ref)
        instance, dot, variable = str(ref).partition(".")
        if not dot or not instance or not variable:
            raise ValueError(f"variable reference must be 'instance.variable', got {ref!r}")
        return cls(instance, variable)

    def __str__(self) -> str:
        return f"{self.instance}.{self.variable}"


@dataclass(frozen=True)
class Component:
    """An FMU in the system: instance ``name``, ``fmu`` file and parameter values set before initialization."""

    name: str
    fmu: Path
    parameters: Mapping[str, ParameterValue] = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    """Output ``source`` feeds input ``target``."""

    source: VariableRef
    target: VariableRef

    def __str__(self) -> str:
        return f"{self.source} -> {self.target}"


@dataclass(frozen=True)
class PowerBond:
    """One effort/flow pair: ``effort`` goes effort side -> flow side, ``flow`` goes flow side -> effort side."""

    name: str
    effort: Connection
    flow: Connection

    @property
    def effort_side(self) -> str:
        """Instance that outputs the effort."""
        return self.effort.source.instance

    @property
    def flow_side(self) -> str:
        """Instance that outputs the flow."""
        return self.flow.source.instance


@dataclass(frozen=True)
class DefaultExperiment:
    """Experiment settings carried by a system file: start/stop time [s] and base step size [s]."""

    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float | None = None


# -- effort / flow classification by physical dimension -----------------------------------------------------
_DIMS = ("kg", "m", "s", "A", "K", "mol", "cd")
_EFFORTS = {
    (1, 1, -2, 0, 0, 0, 0): "force",
    (1, 2, -2, 0, 0, 0, 0): "torque",
    (1, 2, -3, -1, 0, 0, 0): "voltage",
    (1, -1, -2, 0, 0, 0, 0): "pressure",
}
_FLOWS = {
    (0, 1, -1, 0, 0, 0, 0): "velocity",
    (0, 0, -1, 0, 0, 0, 0): "angular velocity",
    (0, 0, 0, 1, 0, 0, 0): "current",
    (0, 3, -1, 0, 0, 0, 0): "volume flow rate",
}
_NAMED_DIMS = {  # fallback for units without a <BaseUnit>
    "N": (1, 1, -2, 0, 0, 0, 0), "kN": (1, 1, -2, 0, 0, 0, 0),
    "N.m": (1, 2, -2, 0, 0, 0, 0), "Nm": (1, 2, -2, 0, 0, 0, 0), "N*m": (1, 2, -2, 0, 0, 0, 0),
    "V": (1, 2, -3, -1, 0, 0, 0), "Pa": (1, -1, -2, 0, 0, 0, 0), "bar": (1, -1, -2, 0, 0, 0, 0),
    "m/s": (0, 1, -1, 0, 0, 0, 0), "rad/s": (0, 0, -1, 0, 0, 0, 0), "1/s": (0, 0, -1, 0, 0, 0, 0),
    "A": (0, 0, 0, 1, 0, 0, 0), "m3/s": (0, 3, -1, 0, 0, 0, 0),
}


def _base_unit(md: ModelDescription, unit: str):
    for u in md.unitDefinitions:
        if u.name == unit:
            return u.baseUnit
    return None


def _dims(md: ModelDescription, unit: str | None) -> tuple[int, ...] | None:
    if unit is None:
        return None
    base = _base_unit(md, unit)
    if base is not None:
        return tuple(int(getattr(base, d)) for d in _DIMS)  # radians are dimensionless here
    return _NAMED_DIMS.get(unit)


def bond_role(md: ModelDescription, variable: ModelVariable) -> tuple[str | None, str | None]:
    """Classify a variable by its unit: (``"effort"`` | ``"flow"`` | None, quantity name | None)."""
    dims = _dims(md, variable_unit(variable))
    if dims in _EFFORTS:
        return "effort", _EFFORTS[dims]
    if dims in _FLOWS:
        return "flow", _FLOWS[dims]
    return None, None


def _units_match(md_a: ModelDescription, unit_a: str | None, md_b: ModelDescription, unit_b: str | None) -> bool:
    if unit_a is None or unit_b is None or unit_a == unit_b:
        return True
    base_a, base_b = _base_unit(md_a, unit_a), _base_unit(md_b, unit_b)
    if base_a is None or base_b is None:
        return False
    key = _DIMS + ("rad", "factor", "offset")
    return all(getattr(base_a, k) == getattr(base_b, k) for k in key)


class System:
    """FMU components, connections and power bonds; buildable in Python or read from SSP / OSP files.

    Parameters
    ----------
    name : str — system name (for messages)

    Example::

        s = System("oscillator")
        s.add_component("mass", "PointMass.fmu", {"m": 2.0, "x0": 0.1})
        s.add_component("spring", "SpringDamper.fmu", {"k": 100.0, "s0": 0.1})
        s.add_bond("a", effort=("spring.F_a", "mass.F"), flow=("mass.v", "spring.v_a"))
        s.connect("mass.x", "sensor.x")  # a plain signal connection
    """

    def __init__(self, name: str = "system"):
        self.name = name
        self.components: dict[str, Component] = {}
        self.connections: list[Connection] = []
        self.bonds: dict[str, PowerBond] = {}
        self.experiment: DefaultExperiment | None = None
        self._descriptions: dict[Path, ModelDescription] = {}
        self._variables: dict[Path, dict[str, ModelVariable]] = {}     # per FMU file: its variables by name

    # -- building -----------------------------------------------------------------------------------------
    def add_component(self, name: str, fmu: str | Path,
                      parameters: Mapping[str, ParameterValue] | None = None) -> Component:
        """Add FMU ``fmu`` as instance ``name`` with ``parameters`` (variable name -> value)."""
        if not name or "." in name:
            raise ValueError(f"component name must be non-empty and contain no '.', got {name!r}")
        if name in self.components:
            raise ValueError(f"component name must be unique, '{name}' already exists")
        component = Component(name, Path(fmu), dict(parameters or {}))
        self.components[name] = component
        return component

    def set_parameter(self, instance: str, variable: str, value: ParameterValue) -> None:
        """Set (or override) one parameter value of component ``instance``."""
        component = self._component(instance)
        params = dict(component.parameters)
        params[variable] = value
        self.components[instance] = Component(component.name, component.fmu, params)

    def connect(self, source: "str | VariableRef", target: "str | VariableRef") -> Connection:
        """Connect output ``source`` to input ``target`` (``"instance.variable"``); returns the connection."""
        connection = Connection(VariableRef.parse(source), VariableRef.parse(target))
        if connection not in self.connections:
            self.connections.append(connection)
        return connection

    def add_bond(self, name: str, effort: tuple, flow: tuple) -> PowerBond:
        """Declare power bond ``name``: ``effort = (effort output, effort input)``, ``flow = (flow output,
        flow input)``; both connections are added if they are not there yet."""
        if name in self.bonds:
            raise ValueError(f"power bond name must be unique, '{name}' already exists")
        bond = PowerBond(name, self.connect(*effort), self.connect(*flow))
        self.bonds[name] = bond
        return bond

    def bond_from_outputs(self, name: str, effort_output: "str | VariableRef",
                          flow_output: "str | VariableRef") -> PowerBond:
        """Declare a bond from its two outputs; the connections must exist (as in the SSP annotation)."""
        e_out, f_out = VariableRef.parse(effort_output), VariableRef.parse(flow_output)
        effort = self._connection_from(e_out, f_out.instance, name)
        flow = self._connection_from(f_out, e_out.instance, name)
        return self.add_bond(name, (effort.source, effort.target), (flow.source, flow.target))

    def _connection_from(self, source: VariableRef, target_instance: str, bond: str) -> Connection:
        found = [c for c in self.connections if c.source == source and c.target.instance == target_instance]
        if len(found) != 1:
            raise CausalityError(
                f"power bond '{bond}': expected exactly one connection from {source} to component "
                f"'{target_instance}', found {len(found)}")
        return found[0]

    # -- model descriptions -------------------------------------------------------------------------------
    def model_description(self, instance: str) -> ModelDescription:
        """Model description of component ``instance`` (read once per FMU file)."""
        path = self._component(instance).fmu
        if path not in self._descriptions:
            if not path.is_file():
                raise SystemDefinitionError(f"component '{instance}': FMU file {path} does not exist")
            try:
                self._descriptions[path] = _read_model_description(path)
            except Exception as exc:
                raise SystemDefinitionError(f"component '{instance}': cannot read {path}: {exc}") from exc
        return self._descriptions[path]

    def variable(self, ref: "str | VariableRef") -> ModelVariable:
        """Model variable of ``"instance.variable"``; SystemDefinitionError if unknown."""
        ref = VariableRef.parse(ref)
        md = self.model_description(ref.instance)
        path = self.components[ref.instance].fmu
        if path not in self._variables:
            self._variables[path] = {v.name: v for v in reversed(md.modelVariables)}   # the first of a name wins
        found = self._variables[path].get(ref.variable)
        if found is None:
            raise SystemDefinitionError(f"component '{ref.instance}' ({md.modelName}) has no variable '{ref.variable}'")
        return found

    def _component(self, instance: str) -> Component:
        try:
            return self.components[instance]
        except KeyError:
            raise SystemDefinitionError(
                f"unknown component '{instance}' (components: {', '.join(self.components) or 'none'})") from None

    # -- checks -------------------------------------------------------------------------------------------
    def validate(self) -> None:
        """Check the whole system; raise the first problem found.

        Raises
        ------
        SystemDefinitionError — unknown component/variable, a parameter that cannot be set or a value of
            another type than its variable's (:meth:`check_parameter`), no components
        CausalityError — connection not output->input, input fed twice, non-Real connection, bond not
            between two components in opposite directions, or a bond with derivative causality (both sides
            impose flow, or both impose effort)
        UnitMismatchError — the ends of a connection carry different units
        """
        if not self.components:
            raise SystemDefinitionError(f"system '{self.name}' has no components")
        for component in self.components.values():
            self._check_parameters(component)
        for bond in self.bonds.values():     # causality of the bonds first: it explains a unit mismatch too
            self._check_bond(bond)
        fed: dict[VariableRef, Connection] = {}
        for c in self.connections:
            self._check_connection(c)
            if c.target in fed:
                raise CausalityError(f"input {c.target} is fed twice: by {fed[c.target].source} and by {c.source}")
            fed[c.target] = c

    def _check_parameters(self, component: Component) -> None:
        for name, value in component.parameters.items():
            self.check_parameter(component.name, name, value)

    def check_parameter(self, instance: str, name: str, value: ParameterValue) -> None:
        """Refuse ``value`` for the parameter ``name`` of component ``instance`` unless its FMU has a settable
        variable of that name that takes the value's type (a Real takes an Integer too): a one-line
        SystemDefinitionError naming the parameter, and the type found and the type expected."""
        what = f"parameter '{name}' of component '{instance}'"
        md = self.model_description(instance)
        try:
            v = self.variable(VariableRef(instance, name))
        except SystemDefinitionError:
            raise SystemDefinitionError(f"{what}: {md.modelName} has no variable '{name}'") from None
        settable = v.causality in ("parameter", "input") or v.initial in ("exact", "approx")
        if v.variability == "constant" or not settable:
            raise SystemDefinitionError(
                f"{what} cannot be set (causality={v.causality}, variability={v.variability}); settable are "
                f"non-constant parameters, inputs and variables with initial=exact/approx")
        found = value_type(value)
        if found not in _TAKES.get(v.type, ()):
            raise SystemDefinitionError(f"{what} = {value!r} is {_a(found or type(value).__name__)}; "
                                        f"{md.modelName}'s variable is {_a(v.type)}")

    def _check_connection(self, c: Connection, units: bool = True) -> None:
        src, dst = self.variable(c.source), self.variable(c.target)
        if src.causality not in ("output", "calculatedParameter"):
            raise CausalityError(f"connection {c}: source {c.source} has causality '{src.causality}', "
                                 f"expected 'output'")
        if dst.causality != "input":
            raise CausalityError(f"connection {c}: target {c.target} has causality '{dst.causality}', "
                                 f"expected 'input'")
        if src.type != "Real" or dst.type != "Real":
            raise CausalityError(f"connection {c}: only Real connections are supported, got "
                                 f"{src.type} -> {dst.type}")
        if not units:
            return
        md_s, md_t = self.model_description(c.source.instance), self.model_description(c.target.instance)
        unit_s, unit_t = variable_unit(src), variable_unit(dst)
        if not _units_match(md_s, unit_s, md_t, unit_t):
            raise UnitMismatchError(f"connection {c}: unit mismatch, {c.source} is in '{unit_s}' but "
                                    f"{c.target} is in '{unit_t}'")
        if unit_s is None or unit_t is None:
            _log.debug("connection %s: unit not declared on both ends, not checked", c)

    def _check_bond(self, bond: PowerBond) -> None:
        e, f = bond.effort, bond.flow
        for c in (e, f):
            self._check_connection(c, units=False)
        a, b = e.source.instance, f.source.instance
        if a == b or e.target.instance != b or f.target.instance != a:
            raise CausalityError(
                f"power bond '{bond.name}': the effort ({e}) and the flow ({f}) must run in opposite "
                f"directions between two different components")
        role_e, q_e = bond_role(self.model_description(a), self.variable(e.source))
        role_f, q_f = bond_role(self.model_description(b), self.variable(f.source))
        if role_e is not None and role_e == role_f:
            imposed = "flow" if role_e == "flow" else "effort"
            raise CausalityError(
                f"power bond '{bond.name}': both sides impose {imposed} ({e.source} is a {q_e}, "
                f"{f.source} is a {q_f}); two {imposed} sources on one bond give derivative causality "
                f"(one side would have to differentiate the other's {imposed}). Put a compliant element "
                f"(e.g. a spring/contact model) on one side so that it outputs the "
                f"{'effort' if imposed == 'flow' else 'flow'}")
        if role_e == "flow" or role_f == "effort":
            raise CausalityError(
                f"power bond '{bond.name}': effort and flow are swapped ({e.source} is a {q_e or 'non-effort'}, "
                f"{f.source} is a {q_f or 'non-flow'}); declare the effort output as effort")
        for c in (e, f):
            self._check_connection(c)

    def __repr__(self) -> str:
        return (f"System({self.name!r}, components={list(self.components)}, "
                f"connections={len(self.connections)}, bonds={list(self.bonds)})")

