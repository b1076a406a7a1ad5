"""Helpers of the FMU tests: an FMU instance addressed by variable names with its log captured, and a runner
of FMI call sequences in a child interpreter (so that a crash or a hang fails a test, not the session)."""
from __future__ import annotations

import json
import math
import subprocess
import sys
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

    def try_initialize(self, start: float = 0.0, **parameters) -> int:
        """``initialize`` returning the status of fmi2ExitInitializationMode instead of raising."""
        self.set_many(parameters)
        self.fmu.setupExperiment(startTime=start)
        self.fmu.enterInitializationMode()
        self.time = start
        return self.call(self.fmu.exitInitializationMode)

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

    def record(self, function, *args) -> list:
        """[status of ``call(function, *args)``, its log messages joined by newlines]."""
        seen = len(self.logs)
        status = self.call(function, *args)
        return [status, "\n".join(m for _, m in self.logs[seen:])]

    def close(self) -> None:
        """Terminate (refused, and ignored, where the instance is not initialised) and free."""
        self.call(self.fmu.terminate)
        self.fmu.freeInstance()


def assert_close(actual, expected, *, rel: float, abs_) -> None:
    """Each value within ``rel`` or ``abs_`` (one bound, or one per value) of its expected value: no default, as
    the tolerance follows from each value's computation."""
    bounds = list(abs_) if isinstance(abs_, (list, tuple)) else [abs_] * len(expected)
    for a, e, bound in zip(actual, expected, bounds, strict=True):
        assert math.isclose(a, e, rel_tol=rel, abs_tol=bound), (actual, expected, bounds)


#: Prepended to every child script: this folder on sys.path, ``Slave`` and the status codes imported,
#: ``emit(result)`` prints the result (JSON) for ``run_child``.
CHILD_PRELUDE = f"""
import json, math, sys
from pathlib import Path
sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})
from fmu_helpers import DISCARD, ERROR, FATAL, OK, WARNING, Slave

def emit(result):
    print("RESULT " + json.dumps(result))
"""


def run_child(script: str, *args: str, cwd: Path, timeout: float = 60.0) -> dict:
    """Run ``CHILD_PRELUDE + script`` (its arguments in sys.argv[1:]) in a fresh interpreter in ``cwd``;
    assert that it exits 0 within ``timeout`` [s] having written nothing to stderr (no traceback, no warning)
    and emitted one result; return that result."""
    try:
        run = subprocess.run([sys.executable, "-c", CHILD_PRELUDE + script, *map(str, args)], cwd=cwd,
                             capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"the child hung for more than {timeout} s:\n{exc.stdout}\n{exc.stderr}") from None
    assert run.returncode == 0 and run.stderr == "", \
        f"exit {run.returncode}\n{run.stdout[-3000:]}\n{run.stderr[-3000:]}"
    lines = [line for line in run.stdout.splitlines() if line.startswith("RESULT ")]
    assert len(lines) == 1 and "Traceback" not in run.stdout, run.stdout[-3000:]
    return json.loads(lines[0][len("RESULT "):])
