"""The FMUs in a minimal FMI 2.0 C host (tests/fmu/c_host/host.c), run as an FMI tool runs them: dlopen,
fmi2Instantiate, initialise, fmi2DoStep, fmi2Terminate, fmi2FreeInstance, dlclose, then a normal return from
main, so exit handlers and library destructors run (pythonfmu 0.7.0's own binary aborts or segfaults there).

The FMUs are the session's (``fmu_dir``), whose linux64 binary the builder replaced by softroll's native
loader (``fmu_src/native``): every run has LD_PRELOAD, PYTHONHOME, PYTHONPATH and SOFTROLL_* unset, the loader
finds libpython and the site-packages in ``resources/softroll_python.txt``. Also here: the physics of each
FMU in the C host, the three FMUs in one process freed in any order, failing calls, and the loader in fmpy.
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
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

from softroll.fmu_src.native import RUNTIME_FILE, find_compiler, runtime_info

HOST_SOURCE = Path(__file__).with_name("c_host") / "host.c"
MODELS = ("SoftLayer", "Disc", "Controller")
RUNS = 20           # clean runs of each FMU alone
G = 9.81            # default gravity of Disc.fmu [m/s2]
UNSET = ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")
FMI2_FUNCTIONS = (    # what pythonfmu 0.7.0's binary exports (nm -D)
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
    "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
    "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
    "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus")


# ---------------------------------------------------------------------------- fixtures and helpers
@pytest.fixture(scope="session")
def compiler() -> list[str]:
    """The C compiler; skips where the native loader cannot be built or run."""
    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        pytest.skip(f"the native loader and the FMUs' binaries are linux64 only, this is {sys.platform} "
                    f"{platform.machine()}")
    cc = find_compiler()
    if cc is None:
        pytest.skip("no C compiler ($CC, cc, gcc, clang): the FMUs keep pythonfmu's binary, host.c cannot be built")
    if runtime_info()["libpython"] is None:
        pytest.skip("this Python has no shared libpython for a C host to load")
    return cc


@pytest.fixture(scope="session")
def built(compiler, fmu_dir) -> dict[str, Path]:
    """The session's FMUs: model -> .fmu, each asserted to carry the native loader's runtime file."""
    fmus = {model: fmu_dir / f"{model}.fmu" for model in MODELS}
    for fmu in fmus.values():
        with zipfile.ZipFile(fmu) as archive:
            assert f"resources/{RUNTIME_FILE}" in archive.namelist(), f"{fmu}: no native loader installed"
    return fmus


@pytest.fixture(scope="session")
def folders(built, unzipped) -> dict[str, Path]:
    """The session's FMUs extracted once (tests/fmu/conftest.py), for runs that change nothing in them."""
    return {model: unzipped[model] for model in MODELS}


@pytest.fixture(scope="session")
def host(compiler, tmp_path_factory) -> Path:
    """host.c compiled with -Werror against fmpy's FMI 2.0 headers."""
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    assert (headers / "fmi2Functions.h").is_file(), f"fmpy ships no FMI 2.0 headers in {headers}"
    binary = tmp_path_factory.mktemp("c_host") / "host"
    build = subprocess.run([*compiler, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O1", f"-I{headers}",
                            "-o", str(binary), str(HOST_SOURCE), "-ldl"], capture_output=True, text=True, timeout=120)
    assert build.returncode == 0, build.stderr
    return binary


#: the sanitizer runtimes preloaded (.ci/sanitize), which must stay first in every process: kept by clean_env
SANITIZERS = " ".join(lib for lib in os.environ.get("LD_PRELOAD", "").split()
                      if Path(lib).name.startswith(("libasan", "libubsan")))


def clean_env(**extra: str) -> dict[str, str]:
    """The caller's environment without LD_PRELOAD (but for the sanitizers'), PYTHONHOME, PYTHONPATH or SOFTROLL_*
    overrides."""
    env = {k: v for k, v in os.environ.items() if k not in UNSET and not k.startswith("SOFTROLL_")}
    return {**env, **({"LD_PRELOAD": SANITIZERS} if SANITIZERS else {}), **extra}


def extract(fmu: Path, folder: Path) -> Path:
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(folder)
    return folder


def value_references(folder: Path) -> dict[str, int]:
    root = ET.parse(folder / "modelDescription.xml").getroot()
    return {v.get("name"): int(v.get("valueReference")) for v in root.iter("ScalarVariable")}


def variables(folder: Path, index: int = 0, get: tuple[str, ...] = (), reals: dict[str, float] | None = None,
              booleans: dict[str, bool] | None = None) -> list[str]:
    """The host's -s, -b and -g options of FMU ``index`` (its folder), variables by name."""
    vr = value_references(folder)
    return ([a for name, value in (reals or {}).items() for a in ("-s", f"{index}:{vr[name]}={value!r}")]
            + [a for name, value in (booleans or {}).items() for a in ("-b", f"{index}:{vr[name]}={int(value)}")]
            + [a for name in get for a in ("-g", f"{index}:{vr[name]}")])


@dataclass
class HostRun:
    returncode: int
    stdout: str
    stderr: str

    @property
    def output(self) -> str:
        return self.stdout + self.stderr

    @property
    def clean(self) -> bool:
        return self.returncode == 0 and "host: done, 0 failed calls" in self.stdout

    def rows(self, model: str) -> list[list[float]]:
        """The "<model> <time> <values>..." lines of one FMU, as numbers."""
        return [[float(x) for x in line.split()[1:]] for line in self.stdout.splitlines()
                if line.split(maxsplit=1)[0:1] == [model]]


def run_host(host: Path, folders: list[Path], *options: str, env: dict[str, str] | None = None) -> HostRun:
    env = clean_env() if env is None else env
    assert not set(UNSET) & set(env) - {"LD_PRELOAD"} and env.get("LD_PRELOAD", "") == SANITIZERS, env
    run = subprocess.run([str(host), *options, *map(str, folders)], capture_output=True, text=True, timeout=120,
                         env=env)
    return HostRun(run.returncode, run.stdout, run.stderr)


# ---------------------------------------------------------------------------- the loader and the physics
def test_loader_exports_pythonfmus_function_set_and_needs_no_libpython(built, tmp_path):
    folder = extract(built["Disc"], tmp_path / "Disc")
    binary = folder / "binaries" / "linux64" / "Disc.so"
    lib = ctypes.CDLL(str(binary))
    assert [name for name in FMI2_FUNCTIONS if not hasattr(lib, name)] == []
    if shutil.which("readelf"):                                     # not linked against libpython
        dynamic = subprocess.run(["readelf", "-d", str(binary)], capture_output=True, text=True).stdout
        assert "(NEEDED)" in dynamic and "libpython" not in dynamic, dynamic
    runtime = (folder / "resources" / RUNTIME_FILE).read_text()
    assert f"libpython={runtime_info()['libpython']}" in runtime


def test_c_host_needs_no_libpython_preload(host, folders):
    """All three FMUs load and step in one process without LD_PRELOAD, PYTHONHOME or PYTHONPATH."""
    run = run_host(host, [folders[model] for model in MODELS], "-d", "0.01", "-n", "1", "-k", "0")
    assert run.clean, run.output
    assert [run.rows(model) for model in MODELS] == [[[0.0], [0.01]]] * len(MODELS)
    assert [line for line in run.stdout.splitlines() if "freed" in line] == [f"host: freed {m}" for m in MODELS]


def test_disc_falls_freely_in_c_host(host, folders):
    x0, y0, v_x0, m, dt, steps = 0.1, 0.3, 0.4, 2.0, 0.01, 10      # 0.1 s of free fall
    zero_efforts = {"contact.F_x": 0.0, "contact.F_y": 0.0, "contact.tau": 0.0, "actuator.F": 0.0}
    folder = folders["Disc"]
    run = run_host(host, [folder], "-l", "-d", repr(dt), "-n", str(steps), *variables(
        folder, get=("contact.x", "contact.y", "contact.v_y", "kinetic_energy"),
        reals={"mass": m, "x0": x0, "y0": y0, "v_x0": v_x0, **zero_efforts}))
    assert run.clean, run.output
    rows = run.rows("Disc")
    assert len(rows) == steps + 1
    rel = 4 * steps * sys.float_info.epsilon        # N exact steps, each rounding x, y and v a few times: 4 N eps
    for k, (t, x, y, v_y, energy) in enumerate(rows):
        assert t == pytest.approx(k * dt, abs=1e-15)
        assert x == pytest.approx(x0 + v_x0 * t, rel=rel)
        assert y == pytest.approx(y0 - 0.5 * G * t**2, rel=rel)
        assert v_y == pytest.approx(-G * t, rel=rel, abs=1e-15)
        assert energy == pytest.approx(0.5 * m * (v_x0**2 + (G * t)**2), rel=2 * rel)   # a square: twice v's error


def rest_to_rest(t: float, start: float, travel: float, duration: float, t_start: float) -> tuple[float, float]:
    """Closed-form 7th-order rest-to-rest move s = 35 u^4 - 84 u^5 + 70 u^6 - 20 u^7: x_d [m], v_d [m/s]."""
    u = min(max((t - t_start) / duration, 0.0), 1.0)
    s = 35 * u**4 - 84 * u**5 + 70 * u**6 - 20 * u**7
    ds = 140 * u**3 - 420 * u**4 + 420 * u**5 - 140 * u**6
    return start + travel * s, travel * ds / duration


def test_controller_follows_pd_law_in_c_host(host, folders, trajectory_round_off):
    move = {"trajectory.start": 0.1, "trajectory.travel": 0.05, "trajectory.duration": 0.06,
            "trajectory.t_start": 0.02}
    kp, kd, x, v = 1500.0, 40.0, 0.105, 0.3                        # inputs held: before, during, after the move
    folder = folders["Controller"]
    run = run_host(host, [folder], "-l", "-d", "0.01", "-n", "10", *variables(
        folder, get=("actuator.F", "x_d", "v_d"),
        reals={**move, "kp": kp, "kd": kd, "actuator.x": x, "actuator.v": v}))
    assert run.clean, run.output
    rows = run.rows("Controller")
    assert len(rows) == 11
    # x_d and v_d: the round-off of the trajectory's 8x8 LAPACK solve (the force's 1e-9 N is about kp and kd times it)
    dx, dv = trajectory_round_off(0.05, 0.06, start=0.1), trajectory_round_off(0.05, 0.06, order=1)
    for t, force, x_d, v_d in rows:
        x_ref, v_ref = rest_to_rest(t, *move.values())
        assert x_d == pytest.approx(x_ref, rel=1e-10, abs=dx) and v_d == pytest.approx(v_ref, rel=1e-10, abs=dv)
        assert force == pytest.approx(kp * (x_ref - x) + kd * (v_ref - v), rel=1e-10, abs=1e-9)


def test_layer_carries_disc_weight_in_c_host(host, folders):
    weight = 5.0 * G
    folder = folders["SoftLayer"]
    run = run_host(host, [folder], "-l", "-d", "1e-4", "-n", "0", *variables(
        folder, get=("contact.F_x", "contact.F_y", "contact.tau"),
        reals={"initial.x": 0.075, "initial.weight": weight}, booleans={"initial.equilibrium": True}))
    assert run.clean, run.output
    (t, f_x, f_y, tau), = run.rows("SoftLayer")
    assert t == 0.0 and f_y == pytest.approx(weight, rel=1e-6)     # static equilibrium: the layer carries m g
    assert abs(f_x) < 1e-6 * weight and abs(tau) < 1e-6 * weight * 0.05


# ---------------------------------------------------------------------------- failing calls
def _missing_slave_module(folder: Path) -> None:
    (folder / "resources" / "slavemodule.txt").write_text("no_such_slave_module\n")


FAILURES = {   # model, host options (given the folder), environment, folder change, exit, output, rows' times
    "parameter_out_of_range": (
        "Disc", lambda f: variables(f, get=("contact.y",), reals={"mass": -1.0}), {}, None, 1,
        ["[fmi2Error]", "invalid parameter: mass", "mass must be > 0 kg, got -1",
         "host: Disc: fmi2ExitInitializationMode at t = 0 s returned fmi2Error"], []),    # refused: no point
    "negative_step": (
        "Disc", lambda f: ["-d", "-1e-3"], {}, None, 1,
        ["[fmi2Error]", "step size must be finite and > 0", "host: Disc: fmi2DoStep at t = 0 s returned fmi2Error"],
        [0.0]),
    "python_exception": (                                                            # the instance survives it
        "Controller", lambda f: ["-s", "0:99999=1"], {}, None, 1,
        ["[fmi2Error]", "fmi2SetReal: KeyError: 99999", "host: Controller: fmi2SetReal at t = 0 s returned fmi2Error"],
        [0.0, 0.001, 0.002]),
    "missing_slave_module": (
        "Controller", lambda f: [], {}, _missing_slave_module, 2,
        ["[fmi2Error]", "ModuleNotFoundError", "no_such_slave_module", "fmi2Instantiate returned NULL"], []),
    "libpython_not_found": (
        "Controller", lambda f: [], {"SOFTROLL_LIBPYTHON": "/nonexistent/libpython3.so"}, None, 2,
        ["[fmi2Error]", "cannot load libpython", "softroll build --standalone", "fmi2Instantiate returned NULL"], []),
}


@pytest.mark.parametrize("case", FAILURES)
def test_failing_call_returns_an_error_status_with_its_cause(host, built, tmp_path, case):
    model, options, env, change, exit_code, expected, times = FAILURES[case]
    folder = extract(built[model], tmp_path / model)
    if change:
        change(folder)
    run = run_host(host, [folder], "-n", "2", *options(folder), env=clean_env(**env))
    assert run.returncode == exit_code, run.output                  # a status, never a signal
    assert [text for text in expected if text not in run.output] == [], run.output
    assert [row[0] for row in run.rows(model)] == pytest.approx(times, abs=1e-15), run.output


# ---------------------------------------------------------------------------- lifecycle (long)
@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_each_fmu_alone_exits_cleanly_every_time(host, built, tmp_path, model):
    failures = []
    for k in range(RUNS):                                           # fresh extraction each time
        run = run_host(host, [extract(built[model], tmp_path / f"run{k}" / model)], "-n", "3")
        if not run.clean or len(run.rows(model)) != 4:
            failures.append(f"run {k}: exit {run.returncode}\n{run.stdout[-500:]}{run.stderr[-500:]}")
    assert failures == [], f"{len(failures)}/{RUNS} runs failed:\n" + "\n".join(failures)


@pytest.mark.slow
@pytest.mark.parametrize("order", list(itertools.permutations(range(len(MODELS)))),
                         ids=lambda order: "-".join(MODELS[i] for i in order))
def test_three_fmus_in_one_process_freed_in_any_order(host, built, tmp_path, order):
    # each folder name has a space and a '%': the host passes a %-escaped URI the loader must decode
    folders = [extract(built[model], tmp_path / f"{model} 100%") for model in MODELS]
    steps, after = 2, 2
    run = run_host(host, folders, "-n", str(steps), "-k", str(after), "-f", ",".join(map(str, order)))
    assert run.clean, run.output
    lines = run.stdout.splitlines()
    freed = [i for i, line in enumerate(lines) if line.startswith("host: freed ")]
    assert [lines[i].split()[-1] for i in freed] == [MODELS[i] for i in order]
    for k in range(len(MODELS) - 1):                                # the others keep stepping after each free
        between = lines[freed[k] + 1:freed[k + 1]]
        assert {line.split()[0] for line in between} == {MODELS[i] for i in order[k + 1:]}, between
    for position, i in enumerate(order):                            # every step of each, none lost or repeated
        times = [row[0] for row in run.rows(MODELS[i])]
        assert times == pytest.approx([1e-3 * n for n in range(1 + steps + after * position)], abs=1e-15)


# ---------------------------------------------------------------------------- the loader in fmpy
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
assert lib.fmi2GetDirectionalDerivative(c, None, 1, None, 0, None, None) == 3     # NULL arrays
assert lib.fmi2SetRealInputDerivatives(c, None, 0, None, None) == 3              # not supported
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


def test_python_host_state_reset_and_unsupported_calls(built, tmp_path):
    """In fmpy the loader takes the host's interpreter (symbols already in the process)."""
    folder = extract(built["Disc"], tmp_path / "Disc")
    run = subprocess.run([sys.executable, "-c", PYTHON_HOST, str(folder)], capture_output=True, text=True,
                         timeout=120, env=clean_env())
    assert run.returncode == 0 and "python host ok" in run.stdout, run.stdout + run.stderr


# ---------------------------------------------------------------------------- another Python, a missing one
@pytest.mark.slow
def test_a_c_host_runs_the_fmus_in_another_python_named_by_the_overrides(host, folders, other_python):
    """SOFTROLL_LIBPYTHON of CPython 3.12 (its version read from the name), its home and a site-packages with
    numpy and scipy: the three FMUs, built under 3.11, run in it and exit cleanly."""
    venv = other_python("3.12", "fmpy", "numpy", "scipy")
    probe = subprocess.run([str(venv / "bin" / "python"), "-c", "import sys, sysconfig; print(sys.base_prefix); "
                            "print(sysconfig.get_config_var('LIBDIR')); print(sysconfig.get_path('purelib'))"],
                           capture_output=True, text=True, check=True).stdout.split("\n")
    home, libdir, site = probe[:3]
    libpython = Path(libdir) / "libpython3.12.so.1.0"
    if not libpython.is_file():
        pytest.skip(f"CPython 3.12 at {home} has no shared libpython")
    env = clean_env(SOFTROLL_LIBPYTHON=str(libpython), SOFTROLL_PYTHONHOME=home, SOFTROLL_PYTHONPATH=site)
    run = run_host(host, [folders[model] for model in MODELS], "-d", "0.01", "-n", "2", "-k", "0", env=env)
    assert run.clean, run.output
    assert "built with Python" not in run.output                  # the version follows the override


@pytest.mark.slow
def test_a_python_without_the_fmus_packages_is_told_what_to_install(folders, other_python):
    """fmpy in a venv without scipy (fmpy brings numpy): instantiating SoftLayer fails in one line that names
    the package and says how to install it or where to point SOFTROLL_PYTHONPATH."""
    venv = other_python("3.12", "fmpy")
    script = ("import sys\nfrom fmpy import read_model_description\nfrom fmpy.fmi2 import FMU2Slave\n"
              "md = read_model_description(sys.argv[1])\nlines = []\n"
              "fmu = FMU2Slave(guid=md.guid, unzipDirectory=sys.argv[1], modelIdentifier="
              "md.coSimulation.modelIdentifier, instanceName='softlayer')\n"
              "try:\n    fmu.instantiate(loggingOn=True, callbacks=None)\nexcept Exception as exc:\n"
              "    print('REFUSED', exc)\n")
    run = subprocess.run([str(venv / "bin" / "python"), "-c", script, str(folders["SoftLayer"])],
                         capture_output=True, text=True, timeout=120)
    output = run.stdout + run.stderr
    assert "REFUSED" in output, output
    line = next(line for line in output.splitlines() if "this FMU imports" in line)
    assert "this FMU imports scipy, which the Python it runs in (CPython 3.12 at" in line, line
    assert "pip install scipy" in line and "SOFTROLL_PYTHONPATH" in line, line
    assert "or use standalone FMUs, which carry their runtime (softroll build --standalone)" in line, line
