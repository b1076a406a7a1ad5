"""Support helpers for softroll's pythonfmu slaves (pythonfmu 0.7.0, FMI 2.0 co-simulation).

The slaves are thin adapters: they declare their variables with the helpers below and call the physics
from short ``initialize`` / ``advance`` hooks. This module knows no physics and imports nothing from
softroll, because ``build_fmu.py`` bundles a copy of it into every FMU under a name unique to that FMU
(``disc_fmi_support``, ``controller_fmi_support``, ``softlayer_fmi_support``): the three FMUs share one
interpreter in a host and must never bundle different code under one module name.

What pythonfmu 0.7.0 does with the FMI calls (checked against its binary) and what this module adds:

* A Python exception in any callback becomes ``fmi2Fatal`` with the message lost. ``SoftrollSlave``
  catches every exception, logs its cause (type, message, file:line) with status error and
  - ``fmi2DoStep``: returns False, which pythonfmu reports as ``fmi2Discard`` (its only non-fatal
    failure status for a step);
  - ``fmi2SetupExperiment`` / ``fmi2EnterInitializationMode`` / ``fmi2ExitInitializationMode``: the
    return value is ignored by pythonfmu, so the call itself returns ``fmi2OK``; the instance is marked
    failed and every later ``fmi2DoStep`` is refused (``fmi2Discard``) with the cause repeated.
* ``fmi2Reset`` re-creates the slave object (its ``__init__``): every value returns to its default.
* ``fmi2GetFMUstate`` keeps the object returned by ``_get_fmu_state``; here it is a deep copy of the
  variables, the time, the failure flag and the model's own state (``get_model_state``), and
  ``_set_fmu_state`` restores deep copies, so one saved state can be restored any number of times.
  Serialisation uses pickle (the default JSON cannot hold numpy arrays).
* pythonfmu's ``Real`` has no unit and its writer no ``<UnitDefinitions>``; ``UnitReal`` and
  ``SoftrollSlave.to_xml`` add both, and the output dependencies on inputs (``Var.depends``).
* Start values: the builder writes ``resources/start_values.json`` (the default experiment and the start
  value of every parameter and input, from softroll's scenarios); the slave declares them.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import pickle
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

__all__ = ["START_VALUES", "UNITS", "UnitReal", "Var", "ParameterError", "ParameterGroup", "SoftrollSlave"]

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


class UnitReal(Real):
    """A pythonfmu ``Real`` that also writes ``unit="..."``; ``unit`` must be a key of ``UNITS``."""

    def __init__(self, name: str, unit: str, **kwargs: Any):
        if unit not in UNITS:
            raise ValueError(f"unit of {name} must be one of {sorted(UNITS)}, got {unit!r}")
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self) -> Element:
        node = super().to_xml()
        real = node.find("Real")
        real.set("unit", self.unit)
        if self.start is not None:          # pythonfmu writes 16 digits; repr round-trips exactly
            real.set("start", repr(float(self.start)))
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

    ``values`` holds the current values: the start values (``start[<prefix><field>]``, else the field's
    default), then what is set through FMI before initialisation; ``build()`` constructs the dataclass,
    whose ``__post_init__`` checks the ranges, and raises ``ParameterError`` with the FMI name of the
    offending field.
    """

    def __init__(self, cls: type, prefix: str, start: Mapping[str, Any]):
        self.cls = cls
        self.prefix = prefix
        self.values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if self.fmi_name(f.name) in start:
                self.values[f.name] = start[self.fmi_name(f.name)]
            elif f.default is not dataclasses.MISSING:
                self.values[f.name] = f.default
            else:
                raise ValueError(f"parameter {self.fmi_name(f.name)} has no start value in {START_VALUES} "
                                 f"and {cls.__name__}.{f.name} no default")

    def fmi_name(self, field: str) -> str:
        """FMI variable name of a dataclass field."""
        return self.prefix + field

    def allowed(self, field: str) -> str:
        """The allowed values of ``field`` in words, as the dataclass's own check states them (it is probed
        with NaN); "any finite number" where it checks nothing else."""
        probe = {**self.values, field: float("nan")}
        try:
            self.cls(**probe)
        except (ValueError, TypeError) as exc:
            message = str(exc)
            start = message.find(" must be ")
            if start >= 0:
                return message[start + len(" must be "):].split(", got", 1)[0]
        return "true or false" if isinstance(self.values[field], bool) else "any finite number"

    def build(self) -> Any:
        """The validated dataclass instance; ``ParameterError`` naming the FMI variable otherwise."""
        for field, value in self.values.items():
            if isinstance(value, float) and not math.isfinite(value):
                raise ParameterError(f"{self.fmi_name(field)} must be a finite number, got {value!r}")
        try:
            return self.cls(**self.values)
        except (ValueError, TypeError) as exc:
            message = str(exc)
            for field in self.values:
                if message.startswith(field + " "):
                    message = self.prefix + message
                    break
            raise ParameterError(message) from exc


class _Ports:
    """A numpy array whose elements are bound to FMI variables (inputs or outputs)."""

    def __init__(self, specs: Sequence[Var], values: np.ndarray, refresh: Optional[Callable[[], None]]):
        self.specs = tuple(specs)
        self.values = values
        self.refresh = refresh


class SoftrollSlave(Fmi2Slave):
    """Base of the softroll slaves: unit-aware variables, exception-safe callbacks, deep state save.

    Subclasses register their variables in ``__init__`` (``add_parameters``, ``add_inputs``,
    ``add_outputs``) and implement

    * ``initialize()`` — called at exit-initialisation: build the physics from the parameter groups
      (``group.build()``) and set the outputs;
    * ``advance(t, dt)`` — one communication step from t [s] over dt [s]: read the input arrays, call the
      physics, write the output arrays;
    * ``get_model_state()`` / ``set_model_state(state)`` — internal state beyond the variables (deep
      copied by the base class), if any.
    """

    author = "softroll"
    license = "MIT"
    version = "0.1.0"

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        self.default_experiment, self.start_values = load_start_values(self.resources)
        self._groups: list[ParameterGroup] = []
        self._inputs: list[_Ports] = []
        self._outputs: list[_Ports] = []
        self._depends: dict[str, Optional[tuple[str, ...]]] = {}
        self._time = 0.0
        self._initialized = False
        self._failure: Optional[str] = None
        self._last_refresh_error: Optional[str] = None

    @property
    def time(self) -> float:
        """Current communication point of the instance [s]."""
        return self._time

    # ------------------------------------------------------------------ registration
    def add_parameters(self, cls: type, prefix: str = "",
                       meta: Optional[Mapping[str, tuple[str, str]]] = None) -> ParameterGroup:
        """Publish every field of the parameter dataclass ``cls`` as an FMI parameter ``<prefix><field>``.

        Unit and description come from ``meta[field] = (unit, description)`` if given, else from the field
        metadata ``{"unit", "description"}``. float -> Real (with unit), int -> Integer, bool -> Boolean,
        all with causality parameter, variability fixed and the start value of :data:`START_VALUES` (else
        the field's default) as start value.
        """
        group = ParameterGroup(cls, prefix, self.start_values)
        for field in dataclasses.fields(cls):
            unit, text = (meta or {}).get(field.name, (field.metadata.get("unit"), field.metadata.get("description")))
            if unit is None or text is None:
                raise ValueError(f"parameter {field.name} of {cls.__name__} needs a unit and a "
                                 "description (field metadata or the slave's mapping)")
            name = group.fmi_name(field.name)
            value = group.values[field.name]
            kind = Boolean if isinstance(value, bool) else Integer if isinstance(value, int) else UnitReal
            extra = {"unit": unit} if kind is UnitReal else {}
            self.register_variable(kind(
                name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=_describe(text, unit), getter=self._parameter_getter(group, field.name),
                setter=self._parameter_setter(group, field.name), **extra))
        self._groups.append(group)
        return group

    def add_inputs(self, specs: Sequence[Var]) -> np.ndarray:
        """Real inputs (continuous) starting at their :data:`START_VALUES`; returns the float array the FMI
        variables read and write."""
        missing = [spec.name for spec in specs if spec.name not in self.start_values]
        if missing:
            raise ValueError(f"inputs {', '.join(missing)} have no start value in {START_VALUES}")
        values = np.array([self.start_values[spec.name] for spec in specs], dtype=float)
        for i, spec in enumerate(specs):
            self.register_variable(UnitReal(
                spec.name, spec.unit, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                description=_describe(spec.text, spec.unit), start=float(values[i]),
                getter=lambda i=i: float(values[i]), setter=lambda v, i=i: values.__setitem__(i, v)))
        self._inputs.append(_Ports(specs, values, None))
        return values

    def add_outputs(self, specs: Sequence[Var], integer: bool = False,
                    refresh: Optional[Callable[[], None]] = None) -> np.ndarray:
        """Outputs (initial=calculated, see ``to_xml``); Real continuous, or Integer discrete if ``integer``.

        ``refresh`` (optional) recomputes the array from the current inputs before every read: direct
        feedthrough. An exception in it is logged and the outputs become NaN (never a fatal).
        """
        values = np.zeros(len(specs), dtype=np.int64 if integer else float)
        ports = _Ports(specs, values, refresh)
        for i, spec in enumerate(specs):
            getter = self._output_getter(ports, i, int if integer else float)
            if integer:
                var = Integer(spec.name, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                              initial=Fmi2Initial.calculated, description=_describe(spec.text, spec.unit),
                              getter=getter,
                              setter=self._output_setter(spec.name))
            else:
                var = UnitReal(spec.name, spec.unit, causality=Fmi2Causality.output,
                               variability=Fmi2Variability.continuous, initial=Fmi2Initial.calculated,
                               description=_describe(spec.text, spec.unit), getter=getter,
                               setter=self._output_setter(spec.name))
            self.register_variable(var)
            self._depends[spec.name] = spec.depends
        self._outputs.append(ports)
        return values

    def _parameter_getter(self, group: ParameterGroup, field: str) -> Callable[[], Any]:
        return lambda: group.values[field]

    def _parameter_setter(self, group: ParameterGroup, field: str) -> Callable[[Any], None]:
        def setter(value: Any) -> None:
            if self._initialized:
                self.log(f"parameter {group.fmi_name(field)} is fixed after initialization; "
                         f"set to {value!r} ignored", Fmi2Status.warning)
            else:
                group.values[field] = value
        return setter

    def _output_getter(self, ports: _Ports, i: int, cast: type) -> Callable[[], Any]:
        def getter() -> Any:
            if ports.refresh is not None:
                self._refresh(ports)
            return cast(ports.values[i])
        return getter

    def _output_setter(self, name: str) -> Callable[[Any], None]:
        def setter(value: Any) -> None:
            self.log(f"{name} is an output and cannot be set; set to {value!r} ignored", Fmi2Status.warning)
        return setter

    def _refresh(self, ports: _Ports) -> None:
        try:
            ports.refresh()
            self._last_refresh_error = None
        except Exception as exc:  # noqa: BLE001 - any error must reach the FMI log, not become fatal
            ports.values[:] = np.nan
            message = f"{self.instance_name}: computing outputs failed at t = {self._time:g} s: {_cause(exc)}"
            if message != self._last_refresh_error:
                self.log(message, Fmi2Status.error)
                self._last_refresh_error = message

    def check_bundled(self, package: Any) -> None:
        """Warn if the component ``package`` (a module object) was imported from outside this FMU and its
        files differ from the bundled copy: a host that imported another version first shadows it."""
        if not self.resources or not getattr(package, "__file__", None):
            return
        bundled = Path(self.resources) / package.__name__
        host = Path(package.__file__).resolve().parent
        if not bundled.is_dir() or not host.is_dir() or host == bundled.resolve():
            return      # nothing to compare (e.g. imported from another, since removed, copy of this FMU)
        differ = sorted(str(f.relative_to(bundled)) for f in bundled.rglob("*.py")
                        if not (host / f.relative_to(bundled)).is_file()
                        or (host / f.relative_to(bundled)).read_bytes() != f.read_bytes())
        if differ:
            self.log(f"{self.instance_name}: package {package.__name__} was imported from {host}, whose "
                     f"{', '.join(differ)} differ from the copy bundled in this FMU; the host's code runs",
                     Fmi2Status.warning)

    def parameter_ranges(self) -> dict[str, str]:
        """FMI parameter name -> its allowed values in words (for the FMU's documentation)."""
        return {group.fmi_name(f): group.allowed(f) for group in self._groups for f in group.values}

    # ------------------------------------------------------------------ hooks
    def initialize(self) -> None:
        """Build the model from the parameters and set the outputs (exit-initialisation)."""

    def advance(self, t: float, dt: float) -> None:
        """Advance the model from t [s] over dt [s] (one communication step)."""
        raise NotImplementedError

    def get_model_state(self) -> Any:
        """Internal state beyond the FMI variables (deep-copied by the caller)."""
        return None

    def set_model_state(self, state: Any) -> None:
        """Restore what ``get_model_state`` returned (receives a private deep copy)."""

    # ------------------------------------------------------------------ guarded FMI callbacks
    def guard(self, where: str, body: Callable[[], None]) -> bool:
        """Run ``body``; on any exception log its cause with status error, mark the instance failed and
        return False instead of raising (a raise would become ``fmi2Fatal`` without the message)."""
        try:
            body()
            return True
        except Exception as exc:  # noqa: BLE001 - see docstring
            self._failure = f"{self.instance_name}: {where} failed at t = {self._time:g} s: {_cause(exc)}"
            self.log(self._failure, Fmi2Status.error)
            return False

    def setup_experiment(self, start_time: float, stop_time: Optional[float] = None,
                         tolerance: Optional[float] = None) -> None:
        def body() -> None:
            if not math.isfinite(start_time):
                raise ValueError(f"start time must be finite, got {start_time!r} s")
            self._time = float(start_time)
        self.guard("setup_experiment", body)

    def enter_initialization_mode(self) -> None:
        self.guard("enter_initialization_mode", lambda: None)

    def exit_initialization_mode(self) -> None:
        def body() -> None:
            for group in self._groups:      # report parameter errors before the model sees them
                group.build()
            self.initialize()
            self._initialized = True
        self.guard("exit_initialization_mode", body)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._failure is not None:
            self.log(f"{self.instance_name}: do_step at t = {current_time:g} s refused, the instance failed "
                     f"earlier: {self._failure}", Fmi2Status.error)
            return False
        if not (math.isfinite(step_size) and step_size > 0.0 and math.isfinite(current_time)):
            self.log(f"{self.instance_name}: do_step refused: step size must be finite and > 0 s and the time "
                     f"finite, got t = {current_time!r} s, dt = {step_size!r} s", Fmi2Status.error)
            return False
        bad = [f"{spec.name} = {float(ports.values[i])!r}" for ports in self._inputs
               for i, spec in enumerate(ports.specs) if not math.isfinite(ports.values[i])]
        if bad:
            self.log(f"{self.instance_name}: do_step at t = {current_time:g} s refused, non-finite input "
                     f"{', '.join(bad)}", Fmi2Status.error)
            return False
        self._time = float(current_time)
        if not self.guard("do_step", lambda: self.advance(float(current_time), float(step_size))):
            return False
        self._time = float(current_time) + float(step_size)
        return True

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self) -> dict[str, Any]:
        return {
            "parameters": [dict(g.values) for g in self._groups],
            "inputs": [p.values.copy() for p in self._inputs],
            "outputs": [p.values.copy() for p in self._outputs],
            "time": self._time,
            "initialized": self._initialized,
            "failure": self._failure,
            "model": copy.deepcopy(self.get_model_state()),
        }

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        for group, values in zip(self._groups, state["parameters"]):
            group.values.update(values)
        for ports, values in zip(self._inputs + self._outputs, state["inputs"] + state["outputs"]):
            ports.values[...] = values
        self._time = state["time"]
        self._initialized = state["initialized"]
        self._failure = state["failure"]
        self.set_model_state(copy.deepcopy(state["model"]))

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return pickle.dumps(state)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        return pickle.loads(state)

    # ------------------------------------------------------------------ model description
    def to_xml(self, model_options: Mapping[str, str] = {}) -> Element:  # noqa: B006 - pythonfmu signature
        """pythonfmu's modelDescription plus ``<UnitDefinitions>``, the output ``dependencies`` and
        ``<InitialUnknowns>``.

        Every output is ``initial="calculated"`` (its value at initialisation follows from the parameters and,
        with direct feedthrough, the inputs), so it has no start value; as an initial unknown it depends on
        every parameter and on the inputs it depends on directly (``Var.depends``; all inputs if unknown).
        """
        root = super().to_xml(dict(model_options))
        units = sorted({v.unit for v in self.vars.values() if isinstance(v, UnitReal)})
        if units:
            definitions = Element("UnitDefinitions")
            for name in units:
                unit = SubElement(definitions, "Unit", name=name)
                if UNITS[name]:
                    SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
            root.insert(list(root).index(root.find("CoSimulation")) + 1, definitions)
        index = {v.name: vr + 1 for vr, v in self.vars.items()}  # ModelVariables are written in vr order
        parameters = [index[v.name] for v in self.vars.values() if v.causality == Fmi2Causality.parameter]
        inputs = [v.name for v in self.vars.values() if v.causality == Fmi2Causality.input]
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        initial = SubElement(structure, "InitialUnknowns") if outputs is not None else None
        for unknown in [] if outputs is None else list(outputs):
            depends = self._depends.get(self.vars[int(unknown.get("index")) - 1].name)
            if depends is not None:
                unknown.set("dependencies", " ".join(str(index[name]) for name in depends))
            on_inputs = inputs if depends is None else depends
            SubElement(initial, "Unknown", index=unknown.get("index"),
                       dependencies=" ".join(str(i) for i in sorted(parameters + [index[n] for n in on_inputs])))
        return root


def _cause(exc: BaseException) -> str:
    """``invalid parameter: message`` for a ParameterError, else ``Type: message (file.py:line in
    function)`` with the innermost frame."""
    if isinstance(exc, ParameterError):
        return f"invalid parameter: {exc}"
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" ({Path(frames[-1].filename).name}:{frames[-1].lineno} in {frames[-1].name})" if frames else ""
    return f"{type(exc).__name__}: {exc}{where}"
