"""FMI variables and units of the softroll slaves (pythonfmu 0.7.0, FMI 2.0).

``UNITS`` (SI base-unit exponents of every unit written), ``UnitReal`` (a ``Real`` with a unit and range),
``RangedInteger``, ``Var`` (one input or output), ``ParameterGroup`` (a parameter dataclass as FMI parameters,
its types, units, ranges and docs read from the schema of its fields, ``softroll.schema``), the port arrays bound
to variables, the start values of ``resources/start_values.json`` and the model description's
``<UnitDefinitions>``, output dependencies and ``<InitialUnknowns>`` (pythonfmu writes none of them).
"""
from __future__ import annotations

import dataclasses
import json
import math
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import DefaultExperiment, Fmi2Causality, Integer, Real

from ..schema import ParameterValueError, Spec, shown, specs

__all__ = ["START_VALUES", "UNITS", "ParameterError", "ParameterGroup", "RangedInteger", "UnitReal", "Var",
           "add_units_and_structure", "load_start_values"]

#: Exponents of the SI base units (FMI 2.0 ``<BaseUnit>``) of every unit softroll writes.
UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N/m3": {"kg": 1, "m": -2, "s": -2},
    "N.s/m3": {"kg": 1, "m": -2, "s": -1},
    "kg.m/s": {"kg": 1, "m": 1, "s": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg.m2/s": {"kg": 1, "m": 2, "s": -1},
    "kg/m3": {"kg": 1, "m": -3},
    "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "Pa": {"kg": 1, "m": -1, "s": -2},
}

#: File in the FMU's resources with the default experiment and the start values, written by the builder.
START_VALUES = "start_values.json"

_SMALL = 32                             # port arrays up to this length are checked for finiteness in Python


def load_start_values(resources: Optional[str]) -> tuple[DefaultExperiment, dict[str, Any]]:
    """(default experiment, start value by FMI variable name) from ``resources/start_values.json``."""
    path = Path(resources or "") / START_VALUES
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        experiment = DefaultExperiment(**data["experiment"])
        values = dict(data["values"])
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise RuntimeError(f"cannot read the FMU's start values from {path}: {exc}") from exc
    return experiment, values


def _describe(text: str, unit: str) -> str:
    """Variable description ending with its unit in brackets, e.g. ``"disc mass [kg]"``."""
    return f"{text} [{unit}]"


def _unused(*_: Any) -> Any:
    """Getter and setter of every variable: SoftrollSlave reads and writes them in ``get_*`` / ``set_*``
    (a closure over the slave here would be a reference cycle)."""
    raise RuntimeError("softroll slaves access their variables through get_* / set_*")


def _set_range(node: Element, minimum: Optional[float], maximum: Optional[float], number: Callable) -> None:
    """Write FMI's ``min`` and ``max`` (inclusive) on a type element, where given."""
    for key, value in (("min", minimum), ("max", maximum)):
        if value is not None:
            node.set(key, repr(number(value)))


class UnitReal(Real):
    """A pythonfmu ``Real`` that also writes ``unit="..."`` (a key of ``UNITS``) and, where given, ``min`` and
    ``max``."""

    def __init__(self, name: str, unit: str, minimum: Optional[float] = None, maximum: Optional[float] = None,
                 **kwargs: Any):
        if unit not in UNITS:
            raise ValueError(f"unit of {name} must be one of {sorted(UNITS)}, got {unit!r}")
        super().__init__(name, **kwargs)
        self.unit, self.minimum, self.maximum = unit, minimum, maximum

    def to_xml(self) -> Element:
        node = super().to_xml()
        real = node.find("Real")
        real.set("unit", self.unit)
        if self.start is not None:          # pythonfmu writes 16 digits; repr round-trips exactly
            real.set("start", repr(float(self.start)))
        _set_range(real, self.minimum, self.maximum, float)
        return node


class RangedInteger(Integer):
    """A pythonfmu ``Integer`` that also writes ``min`` and ``max`` where given."""

    def __init__(self, name: str, minimum: Optional[float] = None, maximum: Optional[float] = None, **kwargs: Any):
        super().__init__(name, **kwargs)
        self.minimum, self.maximum = minimum, maximum

    def to_xml(self) -> Element:
        node = super().to_xml()
        _set_range(node.find("Integer"), self.minimum, self.maximum, int)
        return node


@dataclass(frozen=True)
class Var:
    """One scalar input or output: FMI name, unit (key of ``UNITS``) and description without the unit.

    ``depends`` names the inputs an output depends on directly (direct feedthrough); ``()`` means none
    (a state output), ``None`` leaves the dependencies unknown. Ignored for inputs.
    """

    name: str
    unit: str
    text: str
    depends: Optional[tuple[str, ...]] = ()


class ParameterError(ValueError):
    """A parameter value outside its allowed range; the message names the FMI variable and the range."""



class ParameterGroup:
    """The fields of one frozen parameter dataclass ``cls``, published as FMI parameters ``<prefix><field>``.

    Each field's type, unit, range and doc are its schema (``softroll.schema.Spec``, in the field's metadata).
    ``values`` holds the current values: the start values (``start[<prefix><field>]``, else the field's
    default), then what is set through FMI before initialisation. ``build()`` constructs the dataclass, whose
    ``__post_init__`` checks the ranges, and raises ``ParameterError`` with the FMI name of the offending field.
    """

    def __init__(self, cls: type, prefix: str, start: Mapping[str, Any]):
        self.cls = cls
        self.prefix = prefix
        self.specs: dict[str, Spec] = specs(cls)
        self.values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name not in self.specs:
                raise ValueError(f"{cls.__name__}.{f.name} is not a schema parameter (softroll.schema.parameter)")
            if self.fmi_name(f.name) in start:
                value = start[self.fmi_name(f.name)]
                self.values[f.name] = float(value) if self.specs[f.name].kind is float else value
            elif f.default is not dataclasses.MISSING:
                self.values[f.name] = f.default
            else:
                raise ValueError(f"parameter {self.fmi_name(f.name)} has no start value in {START_VALUES} "
                                 f"and {cls.__name__}.{f.name} no default")

    def fmi_name(self, field: str) -> str:
        """FMI variable name of a dataclass field."""
        return self.prefix + field

    def allowed(self, field: str) -> str:
        """The allowed values of ``field`` in words, from its schema, e.g. ">= 0 and <= interface.mu_static"."""
        return self.specs[field].allowed(prefix=self.prefix)

    def build(self) -> Any:
        """The validated dataclass instance; ``ParameterError`` naming the FMI variable otherwise."""
        try:
            return self.cls(**self.values)
        except ParameterValueError as exc:
            spec = self.specs.get(exc.name)
            if spec is None:
                raise ParameterError(str(exc)) from exc
            bound = self.values[spec.at_most] if spec.at_most else None
            raise ParameterError(f"{self.fmi_name(exc.name)} must be {spec.allowed(bound, self.prefix)}, "
                                 f"got {shown(exc.value)}") from exc
        except (ValueError, TypeError) as exc:      # a check across fields, in the dataclass's own words
            message = str(exc)
            for field in self.values:
                if message.startswith(field + " "):
                    message = self.prefix + message
                    break
            raise ParameterError(message) from exc


class _Ports:
    """A numpy array whose elements are bound to FMI variables (inputs or outputs).

    Outputs with a ``refresh`` (a weak reference to a bound method, or None) are lazy: ``refresh`` recomputes
    the array when a variable of it is read while ``stale``; ``feedthrough``: an output depends on an input
    (``Var.depends`` not empty, or unknown), so a set of an input makes the array stale.
    """

    def __init__(self, specs: Sequence[Var], values: np.ndarray, refresh: Optional[Callable[[], None]]):
        self.specs = tuple(specs)
        self.values = values
        self.refresh = None if refresh is None else (
            weakref.WeakMethod(refresh) if hasattr(refresh, "__self__") else lambda: refresh)
        self.feedthrough = any(spec.depends is None or spec.depends for spec in self.specs)
        self.stale = refresh is not None
        self._checked = values.dtype.kind == "f"           # an integer is always finite
        self._small = len(values) <= _SMALL

    def finite(self) -> bool:
        """Whether every element is finite (a few: checked in Python, quicker than numpy's ufunc call)."""
        if not self._checked:
            return True
        if self._small:
            return all(map(math.isfinite, self.values.tolist()))
        return bool(np.isfinite(self.values).all())

    def non_finite(self) -> list[str]:
        """``name = value`` of each element that is not finite."""
        if self.finite():
            return []
        return [f"{self.specs[i].name} = {float(self.values[i])!r}" for i in np.flatnonzero(~np.isfinite(self.values))]


def add_units_and_structure(root: Element, variables: Mapping[int, Any],
                            dependencies: Mapping[str, Optional[tuple[str, ...]]]) -> Element:
    """Add to pythonfmu's modelDescription ``root`` the ``<UnitDefinitions>`` of the ``UnitReal`` among
    ``variables`` (value reference -> variable), the outputs' ``dependencies`` (``dependencies``: output name ->
    ``Var.depends``) and ``<InitialUnknowns>``; returns ``root``.

    Every output is ``initial="calculated"`` (its value at initialisation follows from the parameters and,
    with direct feedthrough, the inputs), so it has no start value; as an initial unknown it depends on
    every parameter and on the inputs it depends on directly (``Var.depends``; all inputs if unknown).
    """
    units = sorted({v.unit for v in variables.values() if isinstance(v, UnitReal)})
    if units:
        definitions = Element("UnitDefinitions")
        for name in units:
            unit = SubElement(definitions, "Unit", name=name)
            if UNITS[name]:
                SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
        root.insert(list(root).index(root.find("CoSimulation")) + 1, definitions)
    index = {v.name: vr + 1 for vr, v in variables.items()}  # ModelVariables are written in vr order
    parameters = [index[v.name] for v in variables.values() if v.causality == Fmi2Causality.parameter]
    inputs = [v.name for v in variables.values() if v.causality == Fmi2Causality.input]
    structure = root.find("ModelStructure")
    outputs = structure.find("Outputs")
    initial = SubElement(structure, "InitialUnknowns") if outputs is not None else None
    for unknown in [] if outputs is None else list(outputs):
        depends = dependencies.get(variables[int(unknown.get("index")) - 1].name)
        if depends is not None:
            unknown.set("dependencies", " ".join(str(index[name]) for name in depends))
        on_inputs = inputs if depends is None else depends
        SubElement(initial, "Unknown", index=unknown.get("index"),
                   dependencies=" ".join(str(i) for i in sorted(parameters + [index[n] for n in on_inputs])))
    return root
