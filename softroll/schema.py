"""The parameter schema: each parameter's name, type, unit, allowed range and one-line doc, in one place.

A component declares its parameters as dataclass fields made by :func:`parameter`, whose metadata holds a
:class:`Spec`; its ``__post_init__`` calls :func:`validate`. Everything else reads the same specs:

* :func:`parse_value`, the one parser of a value typed on the command line (``--set``, ``--vary``) or written in
  a study file;
* the FMUs' variables: type (Real, Integer, Boolean), unit, ``min`` and ``max``, description
  (``fmu_src.variables.ParameterGroup``) and the FMUs' documentation of the allowed values;
* the SSV files' units and types (``softroll.fmus``), the ``--help`` texts and the README's parameter table
  (:func:`markdown_table`, compared by ``tests/softroll/test_single_source.py``).

A range is given by ``gt``, ``ge``, ``lt``, ``le`` (numbers) and ``at_most`` (the name of another field of the
same dataclass that bounds this one from above, as mu_static bounds mu_kinetic). This module imports nothing of
softroll's: each FMU bundles a copy of it.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any, Iterable, Optional

__all__ = ["KINDS", "ParameterValueError", "Spec", "check_range", "markdown_table", "parameter", "parse_value",
           "shown", "spec_of", "specs", "validate"]

#: the types a parameter may have: FMI Boolean, Integer and Real
KINDS = (bool, int, float)
_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


class ParameterValueError(ValueError):
    """A parameter value of the wrong type or outside its range: ``name``, ``allowed`` (in words) and the value
    found; the message is ``"<name> must be <allowed>, got <value>"``."""

    def __init__(self, name: str, allowed: str, value: Any):
        self.name, self.allowed, self.value = name, allowed, value
        super().__init__(f"{name} must be {allowed}, got {shown(value)}")


def shown(value: Any) -> str:
    """A value as a message prints it: a float to 10 significant digits (0.1 + 0.2 is 0.3), text quoted."""
    if isinstance(value, float):
        return f"{value:.10g}"
    if isinstance(value, str):
        return repr(value)
    return str(value)


@dataclass(frozen=True)
class Spec:
    """One parameter: ``kind`` (bool, int or float), ``unit`` ("1" where it has none), one-line ``doc``, its
    range (``gt``, ``ge``, ``lt``, ``le``; ``at_most``: the field bounding it from above) and where its default
    comes from (``source``)."""

    kind: type
    unit: str
    doc: str
    gt: Optional[float] = None
    ge: Optional[float] = None
    lt: Optional[float] = None
    le: Optional[float] = None
    at_most: Optional[str] = None
    source: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise TypeError(f"a parameter's kind must be one of bool, int, float, got {self.kind!r}")
        if not self.unit or not self.doc:
            raise ValueError("a parameter needs a unit ('1' where it has none) and a doc")
        if self.kind is bool and (self.bounds() or self.at_most):
            raise ValueError("a bool parameter has no range")

    def bounds(self) -> list[tuple[str, float]]:
        """(operator, bound) of each numeric bound, e.g. ``[(">=", 0.0), ("<", 0.5)]``."""
        return [(op, b) for op, b in ((">", self.gt), (">=", self.ge), ("<", self.lt), ("<=", self.le)) if b is not None]

    def allowed(self, bound: Optional[float] = None, prefix: str = "") -> str:
        """The allowed values in words, with the unit: "> 0 m", "an integer >= 1", "true or false",
        ">= 0 and <= mu_static" (``= <bound>`` added where the bounding field's value is given; ``prefix``
        before its name, as an FMU names it: "interface.mu_static")."""
        if self.kind is bool:
            return "true or false"
        words = [f"{op} {b:g}" for op, b in self.bounds()]
        if self.at_most:
            words.append(f"<= {prefix}{self.at_most}" + ("" if bound is None else f" = {shown(float(bound))}"))
        text = " and ".join(words)
        unit = "" if self.unit == "1" else f" {self.unit}"
        if self.kind is int:
            return f"an integer {text}".rstrip() + unit
        return text + unit if text else "a finite number" + (f" [{self.unit}]" if unit else "")

    @property
    def minimum(self) -> Optional[float]:
        """The FMI ``min`` (inclusive: FMI 2.0 has no strict bound; the FMU refuses the bound itself where
        it is strict)."""
        return self.ge if self.ge is not None else self.gt

    @property
    def maximum(self) -> Optional[float]:
        """The FMI ``max`` (inclusive, as :attr:`minimum`); None where unbounded or bounded by another field."""
        return self.le if self.le is not None else self.lt

    def check(self, name: str, value: Any, bound: Optional[float] = None) -> Any:
        """``value`` as ``kind`` where it lies in the range (``bound``: the value of the ``at_most`` field);
        :class:`ParameterValueError` otherwise. A float parameter takes an int; an int one only an integer."""
        allowed = self.allowed(bound)
        if self.kind is bool:
            if isinstance(value, bool) or type(value).__name__ == "bool_":       # numpy.bool_ too
                return bool(value)
            raise ParameterValueError(name, allowed, value)
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ParameterValueError(name, allowed, value)
        if self.kind is int:
            if not isinstance(value, numbers.Integral):
                raise ParameterValueError(name, allowed, value)
            number: Any = int(value)
        else:
            number = float(value)
        ok = math.isfinite(number) and all(
            {">": number > b, ">=": number >= b, "<": number < b, "<=": number <= b}[op] for op, b in self.bounds())
        if not ok or (bound is not None and not number <= bound):
            raise ParameterValueError(name, allowed, value)
        return number


def parameter(default: Any = dataclasses.MISSING, *, unit: str, doc: str, kind: type = float,
              gt: Optional[float] = None, ge: Optional[float] = None, lt: Optional[float] = None,
              le: Optional[float] = None, at_most: Optional[str] = None, source: str = "") -> Any:
    """A dataclass field with its :class:`Spec` in ``metadata["spec"]`` (``unit`` and ``description`` too)."""
    spec = Spec(kind, unit, doc, gt, ge, lt, le, at_most, source)
    return dataclasses.field(default=default, metadata={"spec": spec, "unit": unit, "description": doc})


def spec_of(cls_or_field: Any, name: Optional[str] = None) -> Spec:
    """The spec of field ``name`` of the dataclass ``cls_or_field`` (or of the field object itself)."""
    found = cls_or_field if name is None else next(
        (f for f in dataclasses.fields(cls_or_field) if f.name == name), None)
    if found is None or "spec" not in found.metadata:
        raise KeyError(f"{getattr(cls_or_field, '__name__', cls_or_field)} has no parameter {name!r}")
    return found.metadata["spec"]


def specs(cls: Any) -> dict[str, Spec]:
    """Field name -> spec of every parameter field of the dataclass ``cls`` (its other fields left out)."""
    return {f.name: f.metadata["spec"] for f in dataclasses.fields(cls) if "spec" in f.metadata}


def validate(instance: Any) -> None:
    """Check and convert every parameter field of the frozen dataclass ``instance`` (in ``__post_init__``);
    :class:`ParameterValueError` naming the first field out of its range."""
    for name, spec in specs(type(instance)).items():
        bound = getattr(instance, spec.at_most) if spec.at_most else None
        object.__setattr__(instance, name, spec.check(name, getattr(instance, name), bound))


def parse_value(name: str, spec: Spec, value: Any) -> Any:
    """A parameter's value from text (the command line, a study file) or a value a study file gave natively:
    booleans as true/false, yes/no, on/off or 1/0 (any case), integers as integer literals (or an integral
    number), floats as Python's ``float`` reads them; then checked against the range (``at_most`` is left to :func:`validate`)."""
    if isinstance(value, str):
        text = value.strip()
        if spec.kind is bool:
            if text.lower() not in _TRUE + _FALSE:
                raise ParameterValueError(name, spec.allowed(), value)
            value = text.lower() in _TRUE
        else:
            try:
                value = int(text) if spec.kind is int else float(text)
            except ValueError:
                raise ParameterValueError(name, spec.allowed(), value) from None
    elif spec.kind is int and isinstance(value, float) and value.is_integer():
        value = int(value)                  # a study file's 400.0
    return spec.check(name, value, None)


def check_range(name: str, value: float, unit: str = "", *, gt: Optional[float] = None, ge: Optional[float] = None,
                lt: Optional[float] = None, le: Optional[float] = None) -> None:
    """Raise :class:`ParameterValueError` naming ``name`` and its range unless the number ``value`` lies in it
    (for a derived quantity, or a run option, that is not a dataclass parameter)."""
    Spec(float, unit or "1", name, gt, ge, lt, le).check(name, value)


def markdown_table(groups: Iterable[tuple[str, Any]]) -> str:
    """The parameter table of the README: one row per parameter of each ``(qualifier, instance)`` (a parameter
    dataclass instance, whose values are the defaults shown), with its name, type, unit, allowed values,
    default, doc and source."""
    rows = ["| parameter | type | unit | allowed | default | meaning | source |", "|---|---|---|---|---|---|---|"]
    for qualifier, instance in groups:
        for name, spec in specs(type(instance)).items():
            value = getattr(instance, name)
            default = str(value).lower() if isinstance(value, bool) else f"{value:.12g}"
            cells = [f"{qualifier}`{name}`", spec.kind.__name__, spec.unit, spec.allowed(), default, spec.doc,
                     spec.source or "choice"]
            rows.append("| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |")
    return "\n".join(rows) + "\n"
