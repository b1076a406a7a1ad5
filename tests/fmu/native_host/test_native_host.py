"""softroll's native FMI loader (fmu_src/native) in a plain C host (host.c) and in fmpy.

host.c does what an FMI tool does: dlopen, fmi2Instantiate, initialise, fmi2DoStep, fmi2Terminate,
fmi2FreeInstance, dlclose, then a normal return from main, so exit handlers and library destructors run
(pythonfmu 0.7.0's own binary aborts or segfaults there). The host runs without LD_PRELOAD, PYTHONHOME
or PYTHONPATH: the loader finds libpython and the site-packages from resources/softroll_python.txt.
The FMUs are built once per module with build_fmu.py and passed through ``fmu_src.native.install``.
"""
from __future__ import annotations

import ctypes
import itertools
import os
import platform
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

from fmu_src.native import find_compiler, install, runtime_info

REPO = Path(__file__).resolve().parents[3]
HOST_SOURCE = Path(__file__).with_name("host.c")
MODELS = ("SoftLayer", "Disc", "Controller")
RUNS = 20
FMI2_FUNCTIONS = (    # what pythonfmu 0.7.0's binary exports (nm -D)
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
    "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
    "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
    "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus")


@pytest.fixture(scope="module")
def compiler() -> list[str]:
    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        pytest.skip(f"the native loader is for linux64, this is {sys.platform} {platform.machine()}")
    cc = find_compiler()
    if cc is None:
        pytest.skip("no C compiler ($CC, cc, gcc, clang): cannot build the native loader and host.c")
    if runtime_info()["libpython"] is None:
        pytest.skip("this Python has no shared libpython for a C host to load")
    return cc


@pytest.fixture(scope="module")
def fmus(compiler, tmp_path_factory) -> dict[str, Path]:
    """SoftLayer.fmu, Disc.fmu, Controller.fmu built by build_fmu.py, with the native loader installed."""
    out = tmp_path_factory.mktemp("native_fmus")
    run = subprocess.run([sys.executable, str(REPO / "build_fmu.py"), "--out", str(out)], cwd=REPO,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    built = {model: out / f"{model}.fmu" for model in MODELS}
    for fmu in built.values():
        assert install(fmu), fmu
    return built


@pytest.fixture(scope="module")
def host(compiler, tmp_path_factory) -> Path:
    import fmpy
    binary = tmp_path_factory.mktemp("native_host") / "host"
    build = subprocess.run([*compiler, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O1",
                            f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(binary), str(HOST_SOURCE), "-ldl"],
                           capture_output=True, text=True, timeout=120)
    assert build.returncode == 0, build.stderr
    return binary


def clean_env(**extra: str) -> dict[str, str]:
    """The caller's environment without LD_PRELOAD, PYTHONHOME, PYTHONPATH or SOFTROLL_* overrides."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH") and not k.startswith("SOFTROLL_")}
    return {**env, **extra}


def extract(fmu: Path, folder: Path) -> Path:
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(folder)
    return folder


def value_references(folder: Path) -> dict[str, int]:
    root = ET.parse(folder / "modelDescription.xml").getroot()
    return {v.get("name"): int(v.get("valueReference")) for v in root.iter("ScalarVariable")}


def run_host(host: Path, folders: list[Path], *options: str, env: dict[str, str] | None = None):
    return subprocess.run([str(host), *options, *map(str, folders)], capture_output=True, text=True, timeout=120,
                          env=env or clean_env())


def test_loader_exports_pythonfmus_function_set_and_needs_no_libpython(fmus, tmp_path):
    folder = extract(fmus["Disc"], tmp_path / "Disc")
    binary = folder / "binaries" / "linux64" / "Disc.so"
    lib = ctypes.CDLL(str(binary))
    assert [name for name in FMI2_FUNCTIONS if not hasattr(lib, name)] == []
    if shutil.which("readelf"):                                     # not linked against libpython
        dynamic = subprocess.run(["readelf", "-d", str(binary)], capture_output=True, text=True).stdout
        assert "(NEEDED)" in dynamic and "libpython" not in dynamic, dynamic
    runtime = (folder / "resources" / "softroll_python.txt").read_text()
    assert f"libpython={runtime_info()['libpython']}" in runtime


@pytest.mark.parametrize("model", MODELS)
def test_each_fmu_alone_exits_cleanly_every_time(host, fmus, tmp_path, model):
    failures = []
    for k in range(RUNS):                                           # fresh extraction each time
        run = run_host(host, [extract(fmus[model], tmp_path / f"run{k}" / model)], "-n", "3")
        if run.returncode != 0 or "host: done, 0 failed calls" not in run.stdout:
            failures.append(f"run {k}: exit {run.returncode}\n{run.stdout[-500:]}{run.stderr[-500:]}")
    assert failures == [], f"{len(failures)}/{RUNS} runs failed:\n" + "\n".join(failures)


@pytest.mark.parametrize("order", list(itertools.permutations(range(len(MODELS)))),
                         ids=lambda order: "-".join(MODELS[i] for i in order))
def test_three_fmus_in_one_process_freed_in_any_order(host, fmus, tmp_path, order):
    # each folder name has a space and a '%': the host passes a %-escaped URI the loader must decode
    folders = [extract(fmus[model], tmp_path / f"{model} 100%") for model in MODELS]
    run = run_host(host, folders, "-n", "2", "-k", "2", "-f", ",".join(map(str, order)))
    assert run.returncode == 0 and "host: done, 0 failed calls" in run.stdout, run.stdout + run.stderr
    lines = run.stdout.splitlines()
    freed = [i for i, line in enumerate(lines) if line.startswith("host: freed ")]
    assert [lines[i].split()[-1] for i in freed] == [MODELS[i] for i in order]
    for k in range(len(MODELS) - 1):                                # the others keep stepping after each free
        between = lines[freed[k] + 1:freed[k + 1]]
        alive = {MODELS[i] for i in order[k + 1:]}
        assert {line.split()[1] for line in between if " stepped to " in line} == alive, between


def _missing_slave_module(folder: Path) -> None:
    (folder / "resources" / "slavemodule.txt").write_text("no_such_slave_module\n")


FAILURES = {   # model, host options (given the value references), environment, folder change, exit, output
    "parameter_out_of_range": ("Disc", lambda vr: ["-s", f"0:{vr['mass']}=-1.0"], {}, None, 1,
                               ["[fmi2Error]", "invalid parameter: mass", "fmi2DoStep at t = 0 s returned fmi2Discard"]),
    "negative_step": ("Disc", lambda vr: ["-d", "-1e-3"], {}, None, 1,
                      ["[fmi2Error]", "step size must be finite and > 0", "fmi2DoStep at t = 0 s returned fmi2Discard"]),
    "python_exception": ("Controller", lambda vr: ["-s", "0:99999=1"], {}, None, 1,
                         ["[fmi2Error]", "fmi2SetReal: KeyError: 99999", "fmi2SetReal at t = 0 s returned fmi2Error",
                          "host: Controller stepped to t = 0.001 s"]),
    "missing_slave_module": ("Controller", lambda vr: [], {}, _missing_slave_module, 2,
                             ["[fmi2Error]", "ModuleNotFoundError", "no_such_slave_module",
                              "fmi2Instantiate returned NULL"]),
    "libpython_not_found": ("Controller", lambda vr: [], {"SOFTROLL_LIBPYTHON": "/nonexistent/libpython3.so"}, None, 2,
                            ["[fmi2Error]", "cannot load libpython", "fmi2Instantiate returned NULL"]),
}


@pytest.mark.parametrize("case", FAILURES)
def test_failing_call_returns_an_error_status_with_its_cause(host, fmus, tmp_path, case):
    model, options, env, change, exit_code, expected = FAILURES[case]
    folder = extract(fmus[model], tmp_path / model)
    if change:
        change(folder)
    run = run_host(host, [folder], "-n", "2", *options(value_references(folder)), env=clean_env(**env))
    output = run.stdout + run.stderr
    assert run.returncode == exit_code, output                      # a status, never a signal
    assert [text for text in expected if text not in output] == [], output


PYTHON_HOST = r"""
import ctypes, sys
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
folder = sys.argv[1]
md = read_model_description(folder)
vr = {v.name: v.valueReference for v in md.modelVariables}
fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="Disc", instanceName="disc")
fmu.instantiate()
assert (fmu.getTypesPlatform(), fmu.getVersion()) == ("default", "2.0")
pose = lambda: fmu.getReal([vr["contact.x"], vr["contact.y"]])
initial = pose()
fmu.setReal([vr["v_x0"]], [0.5])
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
fmu.doStep(0.0, 0.01)
saved, at_save = fmu.getFMUstate(), pose()
fmu.doStep(0.01, 0.01)
later = pose()
assert later != at_save
fmu.setFMUstate(saved)
assert pose() == at_save
fmu.doStep(0.01, 0.01)
assert pose() == later
restored = fmu.deSerializeFMUstate(fmu.serializeFMUstate(saved))
fmu.setFMUstate(restored)
assert pose() == at_save
fmu.freeFMUstate(saved)
fmu.freeFMUstate(restored)
try:
    fmu.getInteger([vr["mass"]])
    raise AssertionError("getInteger of a Real returned")
except FMICallException as exc:
    assert exc.status == 3
lib, c = fmu.dll, fmu.component
assert lib.fmi2GetDirectionalDerivative(c, None, 0, None, 0, None, None) == 3
assert lib.fmi2DoStep(None, ctypes.c_double(0.0), ctypes.c_double(1e-3), 1) == 3
assert lib.fmi2GetReal(None, None, 0, None) == 3
fmu.reset()                                    # a new slave object: defaults again
assert pose() == initial
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
fmu.doStep(0.0, 0.01)
fmu.terminate()
fmu.freeInstance()
print("python host ok")
"""


def test_python_host_state_reset_and_unsupported_calls(fmus, tmp_path):
    """In fmpy the loader takes the host's interpreter (symbols already in the process)."""
    folder = extract(fmus["Disc"], tmp_path / "Disc")
    run = subprocess.run([sys.executable, "-c", PYTHON_HOST, str(folder)], capture_output=True, text=True,
                         timeout=120, env=clean_env())
    assert run.returncode == 0 and "python host ok" in run.stdout, run.stdout + run.stderr
