"""The private and undocumented parts of fmpy and pythonfmu that softroll's code relies on, and the public ones
that set its floors (``docs/third-party-api.md``): one test per use, failing with a message that names the
attribute, the project code that uses it and the first release that has it, so that a release that drops or
changes one fails here rather than in a simulation; and tests that ``pyproject.toml``'s floors are at least those
releases, that every recorded use is still in the code, and that the page lists each one."""
from __future__ import annotations

import ctypes
import inspect
import logging
import sys
import tomllib
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from xml.etree.ElementTree import Element

import fmpy
import pytest
import pythonfmu
from fmpy.fmi2 import FMU2Slave
from packaging.requirements import Requirement
from packaging.version import Version
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.builder import FmuBuilder
from pythonfmu.enums import Fmi2Status



REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "third-party-api.md"
#: the project's code outside the tests: where the recorded uses must still be
SOURCES = ("softroll", "cosim", "fmu_src", "softlayer", "disc", "controller", "build_fmu.py", "benchmarks")
INSTALLED = {"fmpy": fmpy.__version__, "pythonfmu": pythonfmu.__version__}


@dataclass(frozen=True)
class Use:
    """One part of a third-party package that the project relies on."""

    package: str        # the distribution, as pyproject.toml names it
    attribute: str      # what is used (as docs/third-party-api.md names it)
    where: str          # the project code that uses it (file:function)
    first: str          # the first release that has it as the project uses it
    token: str          # text of the using code (test_every_recorded_use_is_still_in_the_code)

    def message(self, detail: str) -> str:
        return (f"{self.package} {INSTALLED[self.package]}: {self.attribute}, which {self.where} relies on, "
                f"{detail} (it first shipped in {self.package} {self.first}; see docs/third-party-api.md)")


USES = {u.attribute: u for u in [
    # fmpy: private or undocumented
    Use("fmpy", "FMU2Slave.dll", "cosim/fmu.py:fmi2_functions", "0.1.1", ".dll["),
    Use("fmpy", "fmpy.logging.addLoggerProxy", "cosim/fmu.py:_callbacks", "0.2.18", "addLoggerProxy"),
    Use("fmpy", "fmpy.calloc, fmpy.free", "cosim/fmu.py:_callbacks, benchmarks/bench_leaks.py:_callbacks", "0.1.1",
        "fmpy.calloc"),
    Use("fmpy", "FMICallException.status", "cosim/fmu.py:FmuInstance._call", "0.3.4", "FMICallException"),
    # fmpy: public, but recent enough to set the floor
    Use("fmpy", "ModelDescription.logCategories", "cosim/fmu.py:FmuInstance._enable_logging", "0.3.28",
        "logCategories"),
    Use("fmpy", "fmpy.model_description.ModelVariable", "cosim/fmu.py:variable_unit, cosim/system.py:System.variable",
        "0.3.24", "ModelVariable"),
    # pythonfmu: private or undocumented (its binary's contract with the slave class, which softroll's
    # native loader fmu_src/native/softroll_fmi2.c keeps)
    Use("pythonfmu", "Fmi2Slave.vars", "fmu_src/state_machine.py:SoftrollSlave._entry, ._model_identity, .to_xml",
        "0.3.0", "self.vars"),
    Use("pythonfmu", "Fmi2Slave._get_fmu_state, Fmi2Slave._set_fmu_state",
        "fmu_src/state_machine.py:SoftrollSlave (overrides), fmu_src/native/softroll_fmi2.c:fmi2GetFMUstate, "
        "fmi2SetFMUstate (calls)", "0.4.0", "_get_fmu_state"),
    Use("pythonfmu", "Fmi2Slave._fmu_state_to_bytes, Fmi2Slave._fmu_state_from_bytes",
        "fmu_src/state_machine.py:SoftrollSlave (overrides), fmu_src/native/softroll_fmi2.c:state_bytes, "
        "fmi2DeSerializeFMUstate (calls, on the class)", "0.4.0", "_fmu_state_from_bytes"),
    Use("pythonfmu", "Fmi2Slave._get_log_queue, LogMsg.status/.category/.msg",
        "fmu_src/native/softroll_fmi2.c:new_slave, drain", "0.6.1", "_get_log_queue"),
    Use("pythonfmu", "resources/slavemodule.txt", "fmu_src/native/softroll_fmi2.c:slave_class", "0.3.0",
        "slavemodule.txt"),
    Use("pythonfmu", "Fmi2Slave.to_xml",
        "fmu_src/state_machine.py:SoftrollSlave.to_xml, fmu_src/variables.py:add_units_and_structure", "0.3.0",
        "super().to_xml("),
    Use("pythonfmu", "Real.to_xml", "fmu_src/variables.py:UnitReal.to_xml", "0.3.0", 'find("Real")'),
    Use("pythonfmu", "Fmi2Slave.setup_experiment(start_time, stop_time, tolerance)",
        "fmu_src/state_machine.py:SoftrollSlave.setup_experiment", "0.7.0", "def setup_experiment"),
    Use("pythonfmu", "Fmi2Slave(instance_name=, resources=, logger=, visible=)",
        "fmu_src/native/softroll_fmi2.c:new_slave, slave_class", "0.4.0", "instance_name"),
]}


# ---------------------------------------------------------------------------------------- a probe FMU
PROBE = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class Probe(Fmi2Slave):
    """Records what pythonfmu's binary passes to the hooks that softroll's slaves override."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.stop = self.tolerance = -1.0
        self.restored = 0.0
        for name in ("stop", "tolerance", "restored"):
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete))

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.stop = -1.0 if stop_time is None else stop_time
        self.tolerance = -1.0 if tolerance is None else tolerance
        self.log("probe set up", Fmi2Status.warning)

    def do_step(self, current_time, step_size):
        return True

    def _get_fmu_state(self):
        return {"restored": 7.0}

    def _set_fmu_state(self, state):
        self.restored = state["restored"]

    @staticmethod
    def _fmu_state_to_bytes(state):
        return b"probe:" + repr(state["restored"]).encode()

    @staticmethod
    def _fmu_state_from_bytes(data):
        return {"restored": float(bytes(data)[len(b"probe:"):]) + 1.0}
'''
#: what a binary that calls the slave's hooks by name holds as text
HOOK_NAMES = ("_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes", "_fmu_state_from_bytes", "_get_log_queue",
              "slavemodule.txt", "setup_experiment")


@pytest.fixture(scope="module")
def probe(tmp_path_factory) -> Path:
    """Probe.fmu: pythonfmu's own binary driving the probe slave above."""
    folder = tmp_path_factory.mktemp("probe")
    script = folder / "probe.py"
    script.write_text(PROBE)
    return Path(FmuBuilder.build_FMU(script, dest=folder / "out", canGetAndSetFMUstate=True,
                                     canSerializeFMUstate=True))


def cosim_fmu():
    """``cosim.fmu``, imported where a test needs it: an fmpy that lacks what it imports fails the tests that
    need it, and ``test_model_variable_is_the_class_of_the_model_variables`` says why, rather than the whole
    file failing to import."""
    from softroll.cosim import fmu
    return fmu


@pytest.fixture
def running(probe):
    with cosim_fmu().FmuInstance(probe, "probe_running") as fmu:
        fmu.setup_experiment(0.0, 2.5, 1e-5)
        fmu.enter_initialization_mode()
        fmu.exit_initialization_mode()
        yield fmu


def pythonfmu_binary(fmu: Path) -> bytes:
    """The bytes of pythonfmu's binary in ``fmu`` for this platform (skip where pythonfmu ships none)."""
    with zipfile.ZipFile(fmu) as z:
        names = [n for n in z.namelist() if n.startswith("binaries/") and n.endswith((".so", ".dll", ".dylib"))]
        here = [n for n in names if n.split("/")[1] == fmpy.platform]
        if not here:
            pytest.skip(f"no pythonfmu binary for {fmpy.platform} in {fmu.name}: {names}")
        return z.read(here[0])


def names_in_binary(use: Use, fmu: Path, *names: str) -> None:
    binary = pythonfmu_binary(fmu)
    missing = [n for n in names if n.encode() not in binary]
    assert not missing, use.message(f"is no longer called by pythonfmu's own binary (it names none of {missing})")


# ---------------------------------------------------------------------------------------- fmpy
def test_fmu2slave_dll_is_the_ctypes_library_with_the_hot_path(running):
    use = USES["FMU2Slave.dll"]
    slave = running._slave
    assert isinstance(getattr(slave, "dll", None), ctypes.CDLL), use.message("is gone or no ctypes.CDLL")
    hot_path = cosim_fmu()._HOT_PATH
    functions = cosim_fmu().fmi2_functions(slave)
    assert set(functions) == set(hot_path)
    for name, function in functions.items():
        assert function is not getattr(slave.dll, name), use.message(f"dll[{name!r}] is fmpy's own function object")
        assert tuple(function.argtypes) == hot_path[name] and function.restype is ctypes.c_int
    assert functions["fmi2DoStep"](slave.component, 0.0, 0.5, 1) == 0, use.message("gives an fmi2DoStep that fails")


def test_fmpy_logging_add_logger_proxy_takes_the_callback_structure():
    use = USES["fmpy.logging.addLoggerProxy"]
    try:
        from fmpy.logging import addLoggerProxy
    except ImportError as exc:
        pytest.fail(use.message(f"cannot be imported ({exc}): FMU log messages would reach Python unformatted"))
    # not called here: it keeps one Python callback for the whole process (cosim.fmu's)
    assert callable(addLoggerProxy) and addLoggerProxy.argtypes == [ctypes.c_void_p], use.message(
        f"is not the native function taking a pointer to the callbacks (argtypes {addLoggerProxy.argtypes})")


def test_fmpy_calloc_and_free_are_the_c_allocator():
    use = USES["fmpy.calloc, fmpy.free"]
    from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE

    calloc, free = getattr(fmpy, "calloc", None), getattr(fmpy, "free", None)
    assert calloc is not None and free is not None, use.message("is gone")
    assert calloc.restype is ctypes.c_void_p, use.message(f"calloc returns {calloc.restype}, not a pointer")
    fmi2CallbackAllocateMemoryTYPE(calloc), fmi2CallbackFreeMemoryTYPE(free)   # what cosim.fmu._callbacks makes
    pointer = calloc(4, 8)
    assert pointer and ctypes.string_at(pointer, 32) == bytes(32), use.message("does not give zeroed memory")
    free(pointer)


def test_fmi_call_exception_carries_the_status():
    use = USES["FMICallException.status"]
    try:
        from fmpy.fmi1 import FMICallException
    except ImportError as exc:
        pytest.fail(use.message(f"cannot be imported from fmpy.fmi1 ({exc})"))
    exc = FMICallException(function="fmi2DoStep", status=3)
    assert getattr(exc, "status", None) == 3, use.message("is not the status the call returned")


def test_model_description_log_categories_lists_the_fmus_categories(running):
    use = USES["ModelDescription.logCategories"]
    categories = getattr(running.model_description, "logCategories", None)
    assert categories is not None, use.message("is gone: FmuInstance would enable no FMU log category, and "
                                               "pythonfmu FMUs forward no warning or error")
    assert "logStatusWarning" in [c.name for c in categories], use.message("lacks pythonfmu's categories")


def test_model_variable_is_the_class_of_the_model_variables(probe):
    use = USES["fmpy.model_description.ModelVariable"]
    try:
        from fmpy.model_description import ModelVariable
    except ImportError as exc:
        pytest.fail(use.message(f"cannot be imported ({exc}; fmpy < 0.3.24 calls it ScalarVariable)"))
    variables = fmpy.read_model_description(str(probe)).modelVariables
    assert variables and all(isinstance(v, ModelVariable) for v in variables), use.message("is not their class")
    v = variables[0]
    assert (v.name, v.type, v.causality) == ("stop", "Real", "output") and v.declaredType is None and not v.unit


# ---------------------------------------------------------------------------------------- pythonfmu
class Plain(Fmi2Slave):
    """Variables registered as softroll's slaves do: getters and setters that are never called."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        never = dict(getter=self._never, setter=self._never)
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    **never))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.calculated, **never))
        self.register_variable(Integer("n", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                       **never))
        self.register_variable(Real("u", causality=Fmi2Causality.input, **never))

    @staticmethod
    def _never(*args):
        raise AssertionError("pythonfmu called a variable's getter or setter, not get_* / set_*")

    def get_real(self, vrs):
        return [10.0 + vr for vr in vrs]

    def get_integer(self, vrs):
        return [20 + vr for vr in vrs]

    def do_step(self, current_time, step_size):
        return True


def test_fmi2slave_vars_maps_value_references_to_the_variables_in_order():
    use = USES["Fmi2Slave.vars"]
    slave = Plain(instance_name="vars")
    variables = getattr(slave, "vars", None)
    assert variables is not None, use.message("is gone")
    assert list(variables) == [0, 1, 2, 3], use.message(f"is not keyed 0, 1, ... in order: {list(variables)}")
    assert [v.name for v in variables.values()] == ["k", "y", "n", "u"], use.message("is not in registration order")
    assert all(v.value_reference == vr for vr, v in variables.items()), use.message("keys are not the value references")


def test_fmu_state_hooks_are_what_the_binary_calls(probe, running):
    use = USES["Fmi2Slave._get_fmu_state, Fmi2Slave._set_fmu_state"]
    for name in ("_get_fmu_state", "_set_fmu_state"):
        assert inspect.isfunction(getattr(Fmi2Slave, name, None)), use.message(f"has no method {name}")
    names_in_binary(use, probe, "_get_fmu_state", "_set_fmu_state")
    state = running.get_state()
    running.set_state(state)
    running.free_state(state)
    assert running.get_values(["restored"])["restored"] == 7.0, use.message("is not what fmi2Get/SetFMUstate call")


def test_fmu_state_serialisation_hooks_are_called_on_the_class(probe, running):
    use = USES["Fmi2Slave._fmu_state_to_bytes, Fmi2Slave._fmu_state_from_bytes"]
    for name in ("_fmu_state_to_bytes", "_fmu_state_from_bytes"):
        assert isinstance(inspect.getattr_static(Fmi2Slave, name, None), (staticmethod, classmethod)), use.message(
            f"{name} is not a static or class method (the binary calls it on the class)")
    state = {"a": 1.5}
    assert Fmi2Slave._fmu_state_from_bytes(Fmi2Slave._fmu_state_to_bytes(state)) == state, use.message(
        "does not round-trip a state")
    names_in_binary(use, probe, "_fmu_state_to_bytes", "_fmu_state_from_bytes")
    slave = running._slave
    state = slave.getFMUstate()
    blob = slave.serializeFMUstate(state)
    slave.freeFMUstate(state)
    state = slave.deSerializeFMUstate(blob)
    running.set_state(state)
    running.free_state(state)
    assert bytes(blob) == b"probe:7.0" and running.get_values(["restored"])["restored"] == 8.0, use.message(
        "is not what fmi2SerializeFMUstate / fmi2DeSerializeFMUstate call")


def test_log_queue_is_the_live_list_of_log_messages(probe, caplog):
    use = USES["Fmi2Slave._get_log_queue, LogMsg.status/.category/.msg"]
    slave = Plain(instance_name="log")
    queue = slave._get_log_queue() if hasattr(slave, "_get_log_queue") else None
    assert isinstance(queue, list), use.message(f"returns {type(queue).__name__}, not the list the loader drains")
    slave.log("careful", Fmi2Status.warning)
    assert slave._get_log_queue() is queue and len(queue) == 1, use.message("is not the list log() appends to")
    message = queue[0]
    got = (int(getattr(message, "status", -1)), getattr(message, "category", None), getattr(message, "msg", None))
    assert got == (1, "logStatusWarning", "careful"), use.message(f"holds no LogMsg(status, category, msg): {got}")
    names_in_binary(use, probe, "_get_log_queue")
    with caplog.at_level(logging.WARNING, logger="cosim.fmu"):
        with cosim_fmu().FmuInstance(probe, "probe_log") as fmu:
            fmu._slave.setDebugLogging(True, ["logStatusWarning"])      # whatever fmpy's logCategories say
            fmu.setup_experiment(0.0)
    assert any("probe set up" in r.getMessage() for r in caplog.records if r.name == "cosim.fmu.probe_log"), \
        use.message("did not bring the slave's message to the host's logger")


def test_builder_writes_the_slave_module_into_resources(probe):
    use = USES["resources/slavemodule.txt"]
    with zipfile.ZipFile(probe) as z:
        assert "resources/slavemodule.txt" in z.namelist(), use.message("is not in the FMU")
        first = z.read("resources/slavemodule.txt").decode().splitlines()[0].strip()
    assert first == "probe", use.message(f"does not start with the slave's module name: {first!r}")
    names_in_binary(use, probe, "slavemodule.txt")


def test_to_xml_writes_the_variables_in_value_reference_order_with_starts_from_get():
    use = USES["Fmi2Slave.to_xml"]
    root = Plain(instance_name="xml").to_xml({})
    assert isinstance(root, Element) and root.find("CoSimulation") is not None, use.message("has no <CoSimulation>")
    variables = root.find("ModelVariables")
    names = [v.get("name") for v in variables]
    assert names == ["k", "y", "n", "u"], use.message(f"does not write ModelVariables in vars order: {names}")
    starts = {v.get("name"): (v[0].tag, v[0].get("start")) for v in variables}
    assert starts == {"k": ("Real", "10"), "y": ("Real", None), "n": ("Integer", "22"), "u": ("Real", "13")}, \
        use.message(f"does not take the start values from get_real / get_integer: {starts}")
    outputs = root.find("ModelStructure/Outputs")
    assert outputs is not None and [u.get("index") for u in outputs] == ["2"], use.message(
        "does not index the outputs by value reference + 1 in <ModelStructure><Outputs>")


def test_real_to_xml_is_a_scalar_variable_with_one_real_child():
    use = USES["Real.to_xml"]
    node = Real("x", causality=Fmi2Causality.input, start=0.5).to_xml()
    assert node.tag == "ScalarVariable" and [c.tag for c in node] == ["Real"], use.message(
        f"is not <ScalarVariable><Real/></ScalarVariable>: {node.tag}, {[c.tag for c in node]}")
    assert float(node.find("Real").get("start")) == 0.5


def test_setup_experiment_gets_the_stop_time_and_the_tolerance(running):
    use = USES["Fmi2Slave.setup_experiment(start_time, stop_time, tolerance)"]
    parameters = list(inspect.signature(Fmi2Slave.setup_experiment).parameters)
    assert parameters == ["self", "start_time", "stop_time", "tolerance"], use.message(
        f"has the parameters {parameters}")
    got = running.get_values(["stop", "tolerance"])
    assert got == {"stop": 2.5, "tolerance": 1e-5}, use.message(
        f"is not called with fmi2SetupExperiment's stop time and tolerance by pythonfmu's binary: {got}")


def test_slave_is_made_with_the_keywords_of_pythonfmus_binary():
    use = USES["Fmi2Slave(instance_name=, resources=, logger=, visible=)"]
    assert Fmi2Slave.__name__ == "Fmi2Slave", use.message("is no longer named Fmi2Slave (the loader looks for it)")
    try:
        slave = Plain(instance_name="made", resources="/nowhere", logger=1234, visible=1)
    except TypeError as exc:
        pytest.fail(use.message(f"refuses the keywords ({exc})"))
    got = (slave.instance_name, slave.resources, slave.visible)
    assert got == ("made", "/nowhere", 1), use.message(f"does not keep them: {got}")


# ---------------------------------------------------------------------------------------- the record
def _floor(requirement: Requirement) -> Version | None:
    """The lowest version ``requirement`` admits, as far as its lower bounds say (None: no lower bound)."""
    bounds = [Version(s.version.removesuffix(".*")) for s in requirement.specifier
              if s.operator in (">=", ">", "==", "~=", "===")]
    return max(bounds) if bounds else None


def test_pyproject_floors_cover_the_recorded_releases():
    dependencies = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    requirements = {Requirement(d).name.lower(): Requirement(d) for d in dependencies}
    for package in sorted({u.package for u in USES.values()}):
        needed = max((u for u in USES.values() if u.package == package), key=lambda u: Version(u.first))
        assert package in requirements, f"pyproject.toml does not depend on {package}"
        floor = _floor(requirements[package])
        assert floor is not None and floor >= Version(needed.first), (
            f"pyproject.toml requires {requirements[package]}, but {needed.where} uses {needed.attribute}, "
            f"first in {package} {needed.first}: raise the floor to {package}>={needed.first}")


@lru_cache(maxsize=1)
def _project_code() -> str:
    files = []
    for name in SOURCES:
        path = REPO / name
        files += [path] if path.is_file() else [p for p in sorted(path.rglob("*")) if p.suffix in (".py", ".c")]
    return "\n".join(p.read_text(encoding="utf-8", errors="replace") for p in files)


@pytest.mark.parametrize("attribute", list(USES))
def test_every_recorded_use_is_still_in_the_code(attribute):
    use = USES[attribute]
    assert use.token in _project_code(), (
        f"{use.package} {use.attribute} is no longer used ({use.token!r} is nowhere in {', '.join(SOURCES)}): "
        f"remove it from USES here and from docs/third-party-api.md, and lower the {use.package} floor in "
        "pyproject.toml if it was the one that set it")


def test_the_page_lists_every_recorded_use():
    page = DOC.read_text(encoding="utf-8")
    missing = [a for a, u in USES.items() if f"`{a}`" not in page or f"| {u.first} |" not in page]
    assert not missing, f"docs/third-party-api.md does not list (with its first release) {missing}"
