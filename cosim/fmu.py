"""The choke point for FMI calls: one FMI 2.0 co-simulation instance driven through fmpy.

Every FMI call of the master goes through :class:`FmuInstance`. Each call is logged at debug level on the
``cosim.fmu`` logger, an error status raises :class:`FmuCallError` naming the instance, the call and the
simulation time, and the FMU's own log messages are forwarded to Python logging (logger
``cosim.fmu.<instance>``). Values are exchanged through precomputed value-reference arrays and buffers
(:class:`ValueRefs`), so a get or set costs one ctypes call and no Python-level conversion. Outputs are read
once until a call that could change them (FMI 2.0: a set, a step, a restored state, a reset or an
initialisation call), and what the master records every step comes with the coupled outputs in one call
(:meth:`FmuInstance.read_along`).
"""
from __future__ import annotations

import ctypes
import logging
import shutil
import tempfile
import weakref
from collections import deque
from pathlib import Path
from typing import Any, Iterable, Sequence

import fmpy
import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Boolean,
    fmi2Component,
    fmi2FMUstate,
    fmi2Integer,
    fmi2Real,
    fmi2Status,
    fmi2ValueReference,
)
from fmpy.model_description import ModelDescription, ModelVariable

__all__ = ["FmuCallError", "FmuInstance", "ValueRefs", "fmi2_functions", "variable_unit"]

_log = logging.getLogger("cosim.fmu")
_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_LOG_CATEGORIES = ("logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal")
_LEVEL = (logging.DEBUG, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL, logging.INFO)


# fmpy's native logger proxy keeps one Python callback for the whole process, so a single callback
# dispatches the FMUs' messages by instance name.
_BY_NAME: "weakref.WeakValueDictionary[str, FmuInstance]" = weakref.WeakValueDictionary()
_CALLBACKS: list[fmi2CallbackFunctions] = []


def _fmu_logger(env, instance, status, category, message) -> None:
    name = instance.decode("utf-8", "replace") if instance else "?"
    text = message.decode("utf-8", "replace") if message else ""
    level = _LEVEL[status] if 0 <= status < len(_LEVEL) else logging.ERROR
    target = _BY_NAME.get(name)
    if target is not None and status > 0:
        target._messages.append(text)
    logging.getLogger(f"cosim.fmu.{name}").log(level, "%s", text)


def _callbacks() -> fmi2CallbackFunctions:
    """The process-wide FMI callback structure (logger forwarding to Python logging, calloc/free)."""
    if not _CALLBACKS:
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(_fmu_logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        try:  # native proxy that formats printf-style arguments before calling back into Python
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(callbacks))
        except Exception:  # pragma: no cover - proxy library missing on this platform
            pass
        _CALLBACKS.append(callbacks)
    return _CALLBACKS[0]


class FmuCallError(RuntimeError):
    """An FMI call returned an error status (or the FMU could not be loaded).

    Attributes
    ----------
    instance : str — FMU instance name
    call : str — FMI function, e.g. ``"fmi2DoStep"``
    time : float — simulation time of the call [s]
    status : int | None — FMI status code (3 = error, 4 = fatal), None where no status applies
    """

    def __init__(self, instance: str, call: str, time: float, status: int | None, detail: str = ""):
        label = _STATUS[status] if status is not None and 0 <= status < len(_STATUS) else "failed"
        message = f"FMU instance '{instance}': {call} returned {label} at t = {time:.9g} s"
        super().__init__(message + (f": {detail}" if detail else ""))
        self.instance, self.call, self.time, self.status = instance, call, time, status


#: FMI type -> (its ctypes type, the fmi2Get function that reads it)
_TYPES = {"Real": (fmi2Real, "fmi2GetReal"), "Integer": (fmi2Integer, "fmi2GetInteger"),
          "Enumeration": (fmi2Integer, "fmi2GetInteger"), "Boolean": (fmi2Boolean, "fmi2GetBoolean")}

#: The FMI 2.0 functions of the hot path -> their argument types (fmi2Functions.h; all return fmi2Status)
_HOT_PATH = {f"fmi2{op}{kind}": (fmi2Component, ctypes.POINTER(fmi2ValueReference), ctypes.c_size_t,
                                 ctypes.POINTER(ctype))
             for op in ("Get", "Set") for kind, ctype in (("Real", fmi2Real), ("Integer", fmi2Integer),
                                                          ("Boolean", fmi2Boolean))}
_HOT_PATH["fmi2DoStep"] = (fmi2Component, fmi2Real, fmi2Real, fmi2Boolean)


def fmi2_functions(slave: FMU2Slave) -> dict[str, Any]:
    """The raw ctypes functions of the hot path (fmi2Get/SetReal, -Integer, -Boolean, fmi2DoStep) of a loaded
    fmpy ``FMU2Slave``, by FMI name: one ctypes call each, no fmpy wrapper, the status returned, not checked.

    They come from the slave's shared library (``slave.dll``, the ``ctypes.CDLL`` that fmpy loaded), as new
    function objects typed here from the FMI 2.0 standard, so they depend neither on fmpy's private table of
    functions (``FMU2Slave._functions``, fmpy >= 0.3.26 only) nor on how fmpy types its own; see
    ``docs/third-party-api.md``."""
    functions = {}
    for name, argtypes in _HOT_PATH.items():
        function = slave.dll[name]      # CDLL[name]: a new function object (getattr would share fmpy's)
        function.argtypes, function.restype = argtypes, fmi2Status
        functions[name] = function
    return functions


class ValueRefs:
    """Precomputed value references of some variables of one type of one instance, with a reusable buffer
    (made by :meth:`FmuInstance.refs`).

    Attributes
    ----------
    names : tuple[str, ...] — variable names, in buffer order
    type : str — their FMI type: ``"Real"``, or ``"Integer"`` / ``"Enumeration"`` / ``"Boolean"`` (read only)
    vr : ctypes array — value references
    size : int — number of variables
    buffer : ctypes array — value buffer the FMU writes to / reads from
    values : numpy.ndarray — view of ``buffer`` (float64, or int32 for the other types; overwritten by the
        next get)
    epoch : int — the instance's epoch when ``values`` were read (-1: never)
    """

    __slots__ = ("names", "type", "vr", "size", "buffer", "values", "epoch")

    def __init__(self, names: tuple[str, ...], type: str, vr: Any, buffer: Any, values: np.ndarray):
        self.names, self.type, self.vr, self.size = names, type, vr, len(names)
        self.buffer, self.values, self.epoch = buffer, values, -1

    def __len__(self) -> int:
        return self.size


def _value_refs(names: tuple[str, ...], type: str, vrs: Sequence[int]) -> ValueRefs:
    n = len(names)
    buffer = (_TYPES[type][0] * n)()
    values = np.ctypeslib.as_array(buffer) if n else np.zeros(0)
    return ValueRefs(names, type, (fmi2ValueReference * n)(*vrs), buffer, values)


def variable_unit(variable: ModelVariable) -> str | None:
    """Unit of a model variable: its own ``unit`` or the unit of its declared type (None if neither)."""
    if variable.unit:
        return variable.unit
    declared = variable.declaredType
    return declared.unit if declared is not None and declared.unit else None


class FmuInstance:
    """One instantiated FMI 2.0 co-simulation FMU; every FMI call of the master goes through here.

    Parameters
    ----------
    path : str | Path — the .fmu file
    name : str — instance name (used in log records and errors)
    model_description : ModelDescription | None — already-read description (read from ``path`` if None)

    The FMU is extracted to a private temporary directory (removed by :meth:`close`) and instantiated.
    Whether FMI calls are logged is decided at construction: enable debug logging on ``cosim.fmu``
    before creating the instance to see them. FMU log messages are routed by instance name, so instance
    names should be unique within the process.
    """

    def __init__(self, path: str | Path, name: str, model_description: ModelDescription | None = None):
        self.name = name
        self.path = Path(path)
        self.time = 0.0  # time of the latest call [s], for error messages
        self.model_description = model_description or fmpy.read_model_description(str(self.path))
        md = self.model_description
        if md.coSimulation is None:
            raise FmuCallError(name, "load", 0.0, None, f"{self.path} is not a co-simulation FMU")
        self.variables: dict[str, ModelVariable] = {v.name: v for v in md.modelVariables}
        self.units: dict[str, str | None] = {n: variable_unit(v) for n, v in self.variables.items()}
        self._messages: deque[str] = deque(maxlen=8)  # latest warning/error messages from the FMU
        # the outputs change only through the calls that bump the epoch (a set, a step, a restored state, ...):
        # refs read in the current epoch are not read again, and the ``read_along`` refs come with the next read
        self._epoch = 0
        self._along: list[ValueRefs] = []
        self._combined: dict[ValueRefs, tuple[ValueRefs, list[tuple[ValueRefs, slice]]] | None] = {}
        self._fmu_log = logging.getLogger(f"cosim.fmu.{name}")
        self._debug = _log.isEnabledFor(logging.DEBUG)
        self._unzip = tempfile.mkdtemp(prefix=f"cosim_{name}_")
        _BY_NAME[name] = self
        self._slave: FMU2Slave | None = None
        try:
            fmpy.extract(str(self.path), unzipdir=self._unzip)
            self._slave = FMU2Slave(
                guid=md.guid,
                unzipDirectory=self._unzip,
                modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName=name,
                fmiCallLogger=(lambda msg: _log.debug("[%s] %s", name, msg)) if self._debug else None,
            )
            # hot path: the raw ctypes functions (status checked here), skipping fmpy's per-call wrapper
            self._raw = fmi2_functions(self._slave)
            self._call("fmi2Instantiate", lambda: self._slave.instantiate(callbacks=_callbacks()))
            self._enable_logging()
        except BaseException as exc:            # KeyboardInterrupt too: never leave the extracted folder behind
            if self._slave is not None:
                try:
                    self._slave.freeLibrary()
                except Exception:  # pragma: no cover
                    pass
                self._slave = None
            self._cleanup()
            if isinstance(exc, FmuCallError) or not isinstance(exc, Exception):
                raise
            raise FmuCallError(name, "load", 0.0, None, f"{self.path}: {exc}") from exc
        self._component = self._slave.component
        self._set_real = self._raw["fmi2SetReal"]
        self._do_step = self._raw["fmi2DoStep"]

    # -- logging and errors -------------------------------------------------------------------------------
    def _enable_logging(self) -> None:
        """All FMU log categories when ``cosim.fmu.<instance>`` logs debug, else only the standard
        warning/error categories (pythonfmu, like many FMUs, forwards nothing until this is called)."""
        declared = [c.name for c in getattr(self.model_description, "logCategories", []) or []]  # fmpy >= 0.3.28
        if self._fmu_log.isEnabledFor(logging.DEBUG):
            wanted = []
        else:
            wanted = [c for c in declared if c in _LOG_CATEGORIES]
            if not wanted:
                return
        categories = (ctypes.c_char_p * len(wanted))(*(c.encode() for c in wanted))
        self._call("fmi2SetDebugLogging", self._slave.fmi2SetDebugLogging, self._slave.component, 1,
                   len(wanted), categories if wanted else None)

    def _error(self, call: str, status: int) -> FmuCallError:
        detail = "; ".join(self._messages)
        self._messages.clear()
        return FmuCallError(self.name, call, self.time, status, detail)

    def _call(self, call: str, fn, *args):
        """Slow-path call through fmpy (which raises FMICallException on status > warning)."""
        if self._debug:
            _log.debug("%s.%s%s at t = %.9g s", self.name, call, args if args else "()", self.time)
        try:
            return fn(*args)
        except FMICallException as exc:
            raise self._error(call, exc.status) from None

    # -- variables ----------------------------------------------------------------------------------------
    def variable(self, name: str) -> ModelVariable:
        """Model variable ``name``; KeyError naming the instance if it does not exist."""
        try:
            return self.variables[name]
        except KeyError:
            raise KeyError(f"FMU instance '{self.name}' has no variable '{name}'") from None

    def refs(self, names: Sequence[str], type: str = "Real") -> ValueRefs:
        """Precompute value references and a buffer for the variables ``names``, all of FMI type ``type``
        (a key of ``_TYPES``); TypeError naming a variable of another type."""
        for n in names:
            if self.variable(n).type != type:
                raise TypeError(f"variable '{self.name}.{n}' is {self.variables[n].type}, not {type}")
        return _value_refs(tuple(names), type, [self.variables[k].valueReference for k in names])

    def real_refs(self, names: Sequence[str]) -> ValueRefs:
        """``refs(names)`` for Real variables (what :meth:`set_real` takes)."""
        return self.refs(names, "Real")

    def read_along(self, refs: ValueRefs) -> None:
        """Read the Real ``refs`` in the same fmi2GetReal as the next :meth:`get` of other Real refs (what the
        master records every step, along with the coupled outputs), where no call in between could change them."""
        self._along.append(refs)
        self._combined.clear()

    def get(self, refs: ValueRefs) -> np.ndarray:
        """The variables of ``refs``; returns ``refs.values`` (a view, overwritten by the next get). Read
        unless they were since the last call that could change them (FMI 2.0: a set, a step, a restored
        state, a reset or an initialisation call)."""
        if refs.epoch != self._epoch:
            combined = self._with_along(refs) if self._along else None
            if combined is None or not self._read_combined(refs, *combined):
                self._read(refs)
            refs.epoch = self._epoch
        return refs.values

    def _read(self, refs: ValueRefs) -> np.ndarray:
        if refs.size:
            call = _TYPES[refs.type][1]
            if self._debug:
                _log.debug("%s.%s(%s) at t = %.9g s", self.name, call, refs.names, self.time)
            status = self._raw[call](self._component, refs.vr, refs.size, refs.buffer)
            if status > 1:
                raise self._error(call, status)
        return refs.values

    def _with_along(self, refs: ValueRefs) -> tuple[ValueRefs, list[tuple[ValueRefs, slice]]] | None:
        """(refs and the ``read_along`` refs in one, where each of those lies in it), None if ``refs`` is not
        Real or is one of them; made once per refs."""
        if refs in self._combined:
            return self._combined[refs]
        combined = None
        if refs.type == "Real" and not any(refs is a for a in self._along):
            parts, offset = [], refs.size
            for a in self._along:
                parts.append((a, slice(offset, offset + a.size)))
                offset += a.size
            names = refs.names + sum((a.names for a in self._along), ())
            vrs = list(refs.vr) + [vr for a in self._along for vr in a.vr]
            combined = _value_refs(names, "Real", vrs), parts
        self._combined[refs] = combined
        return combined

    def _read_combined(self, refs: ValueRefs, combined: ValueRefs, parts: list[tuple[ValueRefs, slice]]) -> bool:
        """Read ``refs`` and the ``read_along`` refs in one call; False where that fails (then ``refs`` is
        read alone, so that a failure is the failure of the variables asked for)."""
        try:
            values = self._read(combined)
        except FmuCallError:
            return False
        refs.values[:] = values[: refs.size]
        for along, part in parts:
            along.values[:] = values[part]
            along.epoch = self._epoch
        return True

    def set_real(self, refs: ValueRefs, values: np.ndarray | Sequence[float]) -> None:
        """Write ``values`` (one per variable of ``refs``, in order) to the FMU."""
        self._epoch += 1
        if refs.size:
            refs.values[:] = values
            if self._debug:
                _log.debug("%s.fmi2SetReal(%s, %s) at t = %.9g s", self.name, refs.names, refs.values, self.time)
            status = self._set_real(self._component, refs.vr, refs.size, refs.buffer)
            if status > 1:
                raise self._error("fmi2SetReal", status)

    def set_values(self, values: dict[str, Any]) -> None:
        """Set variables of any type by name (parameters, start values); slow path, not for stepping."""
        self._epoch += 1
        groups: dict[str, tuple[list[int], list[Any]]] = {}
        for name, value in values.items():
            v = self.variable(name)
            kind = {"Enumeration": "Integer"}.get(v.type, v.type)
            refs, vals = groups.setdefault(kind, ([], []))
            refs.append(v.valueReference)
            vals.append(value)
        setters = {"Real": self._slave.setReal, "Integer": self._slave.setInteger,
                   "Boolean": self._slave.setBoolean, "String": self._slave.setString}
        for kind, (refs, vals) in groups.items():
            self._call(f"fmi2Set{kind}", setters[kind], refs, vals)

    def get_values(self, names: Iterable[str]) -> dict[str, Any]:
        """Read variables of any type by name; slow path, not for stepping."""
        getters = {"Real": self._slave.getReal, "Integer": self._slave.getInteger,
                   "Boolean": self._slave.getBoolean, "String": self._slave.getString,
                   "Enumeration": self._slave.getInteger}
        out = {}
        for name in names:
            v = self.variable(name)
            out[name] = self._call(f"fmi2Get{v.type}", getters[v.type], [v.valueReference])[0]
        return out

    # -- life cycle ---------------------------------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        """fmi2SetupExperiment with start time [s], optional stop time [s] and relative tolerance [-]."""
        self.time = start_time
        self._epoch += 1
        self._call("fmi2SetupExperiment", self._slave.setupExperiment, tolerance, start_time, stop_time)

    def enter_initialization_mode(self) -> None:
        self._epoch += 1
        self._call("fmi2EnterInitializationMode", self._slave.enterInitializationMode)

    def exit_initialization_mode(self) -> None:
        self._epoch += 1
        self._call("fmi2ExitInitializationMode", self._slave.exitInitializationMode)

    def do_step(self, time: float, step_size: float) -> None:
        """fmi2DoStep from communication point ``time`` [s] over ``step_size`` [s]."""
        self.time = time
        self._epoch += 1
        if self._debug:
            _log.debug("%s.fmi2DoStep(%.17g, %.17g)", self.name, time, step_size)
        status = self._do_step(self._component, time, step_size, 1)
        if status > 1:
            raise self._error("fmi2DoStep", status)
        self.time = time + step_size

    @property
    def can_handle_state(self) -> bool:
        """Whether the FMU supports fmi2GetFMUstate / fmi2SetFMUstate."""
        return bool(self.model_description.coSimulation.canGetAndSetFMUstate)

    def get_state(self) -> fmi2FMUstate:
        """Snapshot of the FMU state (free it with :meth:`free_state`)."""
        state = fmi2FMUstate()
        self._call("fmi2GetFMUstate", self._slave.fmi2GetFMUstate, self._component, ctypes.byref(state))
        return state

    def set_state(self, state: fmi2FMUstate, time: float | None = None) -> None:
        """Restore a snapshot taken with :meth:`get_state`; ``time`` [s] is the snapshot's time."""
        if time is not None:
            self.time = time
        self._epoch += 1
        self._call("fmi2SetFMUstate", self._slave.fmi2SetFMUstate, self._component, state)

    def free_state(self, state: fmi2FMUstate) -> None:
        self._call("fmi2FreeFMUstate", self._slave.fmi2FreeFMUstate, self._component, ctypes.byref(state))

    def reset(self) -> None:
        """fmi2Reset: back to the instantiated state (parameters must be set again)."""
        self.time = 0.0
        self._epoch += 1
        self._call("fmi2Reset", self._slave.reset)

    def terminate(self) -> None:
        self._epoch += 1
        self._call("fmi2Terminate", self._slave.terminate)

    def close(self) -> None:
        """Free the instance and the library and delete the extracted files (idempotent, never raises)."""
        if self._slave is not None:
            try:
                self._slave.freeInstance()
            except Exception as exc:  # pragma: no cover - a broken FMU must not block cleanup
                _log.warning("freeing FMU instance '%s' failed: %s", self.name, exc)
            self._slave = None
        self._cleanup()

    def _cleanup(self) -> None:
        shutil.rmtree(self._unzip, ignore_errors=True)

    def __enter__(self) -> "FmuInstance":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"FmuInstance({self.name!r}, {self.path.name!r})"
