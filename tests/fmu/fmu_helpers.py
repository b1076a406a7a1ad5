"""Helpers of the FMU tests: an FMU instance addressed by variable names with its log captured."""
from __future__ import annotations

import math
from pathlib import Path

from fmpy import calloc, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE)

OK, WARNING, DISCARD, ERROR, FATAL = range(5)


class Slave:
    """One FMU instance (fmpy FMU2Slave) addressed by variable names, with its log messages captured.

    ``logs`` holds (status, message); ``call(f, ...)`` returns the FMI status instead of raising.
    """

    def __init__(self, folder: Path, instance: str = "instance"):
        self.md = read_model_description(str(folder))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.logs: list[tuple[int, str]] = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(folder),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.time = 0.0

    def _log(self, env, name, status, category, message) -> None:
        self.logs.append((status, message.decode()))

    def set(self, **values) -> None:
        """Set variables given as name=value; use ``set_many`` for names with dots."""
        self.set_many(values)

    def set_many(self, values: dict) -> None:
        for name, value in values.items():
            v = self.vars[name]
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean}[v.type]
            setter([v.valueReference], [value])

    def get(self, *names: str) -> list:
        out = []
        for name in names:
            v = self.vars[name]
            getter = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger, "Boolean": self.fmu.getBoolean}[v.type]
            out.append(getter([v.valueReference])[0])
        return out

    def outputs(self) -> list:
        return self.get(*[v.name for v in self.md.modelVariables if v.causality == "output"])

    def initialize(self, start: float = 0.0, **parameters) -> None:
        self.set_many(parameters)
        self.fmu.setupExperiment(startTime=start)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.time = start

    def step(self, dt: float) -> int:
        """One doStep from the instance's time; returns the FMI status (0 = OK)."""
        status = self.call(self.fmu.doStep, self.time, dt)
        if status == OK:
            self.time += dt
        return status

    def call(self, function, *args) -> int:
        try:
            function(*args)
            return OK
        except FMICallException as exc:
            return exc.status

    def errors(self) -> list[str]:
        return [m for s, m in self.logs if s == ERROR]

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def assert_close(actual, expected, rel=1e-12, abs_=1e-12) -> None:
    for a, e in zip(actual, expected, strict=True):
        assert math.isclose(a, e, rel_tol=rel, abs_tol=abs_), (actual, expected)
