"""Standalone FMUs (``softroll build --standalone``): they carry their runtime, and their model runs in a process
of its own, so they run on a machine without Python and in any host, whatever its own Python.

* sizes within their targets (SoftLayer 80 MB, the others 40 MB);
* a C host in a mount namespace that hides every Python installation (the venv, pyenv, /usr/lib/python3*,
  /usr/local/lib/python3*; needs root and ``unshare``): each FMU 20 times, each from a fresh extraction, clean
  exits and outputs equal to the ordinary FMUs' to 1e-12;
* fmpy under CPython 3.12 and 3.13, in venvs that have only fmpy (and its numpy: no scipy);
* libcosim from the standalone SSP;
* FMU states (saved, serialised, restored) and log records cross the model process as in the ordinary FMU,
  through the shared memory channel and, for messages larger than it, through the socket;
* a model process that dies is the call's error, not the host's end.
Slow: the standalone build takes about 30 s."""
from __future__ import annotations

import glob
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from softroll.build import build_standalone_all
from softroll.fmus import SSP_FILE

from test_fmu_c_host import MODELS, clean_env, compiler, host, run_host, variables  # noqa: F401 (fixtures)

pytestmark = pytest.mark.slow

#: each FMU's run in the C host: its options (read through ``variables``) and what it reads
RUNS = {
    "SoftLayer": dict(get=("contact.F_x", "contact.F_y", "contact.tau", "max_deformation"),
                      reals={"contact.v_x": 0.05, "contact.omega": -1.0}),
    "Disc": dict(get=("contact.x", "contact.y", "contact.v_y", "kinetic_energy"),
                 reals={"contact.F_y": 40.0, "actuator.F": 3.0}),
    "Controller": dict(get=("actuator.F", "x_d", "v_d"), reals={"actuator.x": 0.07}),
}
STEPS = ("-d", "0.001", "-n", "20")
LIMIT_MB = {"SoftLayer": 80, "Disc": 40, "Controller": 40}


@pytest.fixture(scope="module")
def standalone(tmp_path_factory) -> Path:
    return build_standalone_all(tmp_path_factory.mktemp("standalone"), log=None)[0].parent


def _extract(fmu: Path, folder: Path) -> Path:
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(folder)
    return folder


def test_standalone_fmus_are_within_their_size_targets(standalone):
    for model, limit in LIMIT_MB.items():
        size = (standalone / f"{model}.fmu").stat().st_size / 1e6
        assert size <= limit, f"{model}.fmu is {size:.1f} MB, more than {limit} MB"
        with zipfile.ZipFile(standalone / f"{model}.fmu") as archive:
            names = set(archive.namelist())
        assert {"resources/runtime/bin/softroll_server", f"resources/runtime/{model}.so",
                f"binaries/linux64/{model}.so"} <= names
        assert not any(n.startswith("resources/runtime/bin/python") for n in names)     # no interpreter binary
        assert not any(n.startswith("binaries/win64/") for n in names)


def _hidden_python_mounts() -> list[str]:
    """Every Python installation of this machine: the venv, pyenv, the system's and /usr/local's."""
    roots = {sys.prefix, sys.base_prefix, os.environ.get("PYENV_ROOT", os.path.expanduser("~/.pyenv"))}
    roots |= set(glob.glob("/usr/lib/python3*")) | set(glob.glob("/usr/local/lib/python3*"))
    roots = {os.path.realpath(r) for r in roots if os.path.isdir(r)}
    return sorted(r for r in roots if not any(r != o and r.startswith(o + os.sep) for o in roots))   # outermost


def test_a_c_host_runs_each_standalone_fmu_20_times_where_there_is_no_python(standalone, fmu_dir, host, tmp_path):
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("hiding the Python installations needs root and unshare (a mount namespace)")
    expected = {}
    for model in MODELS:                                    # the ordinary FMUs, here, with Python
        folder = _extract(fmu_dir / f"{model}.fmu", tmp_path / "ordinary" / model)
        run = run_host(host, [folder], *STEPS, *variables(folder, **RUNS[model]))
        assert run.clean, run.output
        expected[model] = np.array(run.rows(model))
    folders = {model: [_extract(standalone / f"{model}.fmu", tmp_path / "fresh" / f"{model}{i}") for i in range(20)]
               for model in MODELS}
    hide = _hidden_python_mounts()
    script = "set -e\n" + "".join(f"mount -t tmpfs none '{root}'\n" for root in hide)
    script += ("for p in python3 python python3.11; do if $p -c 'import sys' >/dev/null 2>&1; then "
               "echo \"python: $(command -v $p) runs\"; fi; done\n")
    results = tmp_path / "results"
    results.mkdir()
    for model in MODELS:
        for i, folder in enumerate(folders[model]):
            options = " ".join(f"'{a}'" for a in (*STEPS, *variables(folder, **RUNS[model])))
            script += (f"'{host}' {options} '{folder}' > '{results}/{model}{i}.out' 2>&1; "
                       f"echo $? > '{results}/{model}{i}.rc'\n")
    env = {k: v for k, v in clean_env().items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    run = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=900,
                         env=env)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "python:" not in run.stdout, f"a Python still runs: {run.stdout}"     # /usr/bin's has no stdlib left
    for model in MODELS:
        for i in range(20):
            output = (results / f"{model}{i}.out").read_text()
            assert (results / f"{model}{i}.rc").read_text().strip() == "0", output[-2000:]
            assert "host: done, 0 failed calls" in output, output[-2000:]
            rows = np.array([[float(x) for x in line.split()[1:]] for line in output.splitlines()
                             if line.split(maxsplit=1)[0:1] == [model]])
            np.testing.assert_allclose(rows, expected[model], rtol=1e-12, atol=1e-12, err_msg=f"{model} run {i}")


#: fmpy drives SoftLayer alone, the disc rolling at the Case 2 start; the wrench, and whether scipy is here
FMPY_HOST = r"""
import json, sys
from fmpy import simulate_fmu
result = simulate_fmu(sys.argv[1], stop_time=0.02, step_size=1e-3, output=["contact.F_x", "contact.F_y", "contact.tau"],
                      start_values={"contact.v_x": 0.05, "contact.omega": -1.0})
print(json.dumps({"scipy": "scipy" in sys.modules, "python": "%d.%d" % sys.version_info[:2],
                  "wrench": [result[n].tolist() for n in ("contact.F_x", "contact.F_y", "contact.tau")]}))
"""


def _fmpy(python: str, fmu: Path, cwd: Path) -> dict:
    run = subprocess.run([python, "-c", FMPY_HOST, str(fmu)], capture_output=True, text=True, timeout=300, cwd=cwd)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.splitlines()[-1])


@pytest.mark.parametrize("version", ["3.12", "3.13"])
def test_fmpy_under_a_newer_python_without_scipy_runs_the_standalone_softlayer(version, standalone, fmu_dir,
                                                                              tmp_path, other_python):
    venv = other_python(version, "fmpy")
    missing = subprocess.run([str(venv / "bin" / "python"), "-c", "import scipy"], capture_output=True)
    assert missing.returncode != 0                                      # the venv has no scipy
    here = _fmpy(sys.executable, fmu_dir / "SoftLayer.fmu", tmp_path)   # the ordinary FMU, in this Python
    there = _fmpy(str(venv / "bin" / "python"), standalone / "SoftLayer.fmu", tmp_path)
    assert there["python"] == version and not there["scipy"]
    np.testing.assert_allclose(there["wrench"], here["wrench"], rtol=1e-12, atol=1e-12)


def test_libcosim_runs_the_standalone_ssp_from_the_equilibrium(standalone):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    execution = CosimExecution.from_ssp_file(str(standalone / SSP_FILE), step_size=500_000)
    observer = CosimObserver.create_last_value()
    assert execution.add_observer(observer)
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    ref = {v.name.decode(): v.reference for v in execution.slave_variables(index["softlayer"])}["contact.F_y"]
    assert execution.simulate_until(int(2e-3 * 1e9))
    assert observer.last_real_values(index["softlayer"], [ref])[0] == pytest.approx(49.05, rel=1e-3)


#: fmpy: a SoftLayer steps, saves and serialises its state, steps on, restores the deserialised state and steps
#: the same steps again, then takes a refused step; prints the state's size and digest, the outputs and the log
STATE_SESSION = r"""
import hashlib, json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
    fmi2CallbackFreeMemoryTYPE, calloc, free
folder = extract(sys.argv[1])
md = read_model_description(folder)
vr = {v.name: v.valueReference for v in md.modelVariables}
log = []
callbacks = fmi2CallbackFunctions()
callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, message: log.append(
    [status, category.decode(), message.decode()]))
callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="SoftLayer", instanceName="softlayer")
fmu.instantiate(callbacks=callbacks)
fmu.setupExperiment(startTime=0.0); fmu.enterInitializationMode(); fmu.exitInitializationMode()
out = [vr["contact.F_x"], vr["contact.F_y"], vr["contact.tau"]]
fmu.setReal([vr["contact.v_x"], vr["contact.omega"]], [0.05, -1.0])
for k in range(3):
    fmu.doStep(k * 1e-3, 1e-3)
state = fmu.getFMUstate()
data = fmu.serializeFMUstate(state)
runs = []
for restore in (False, True):
    if restore:
        fmu.setFMUstate(fmu.deSerializeFMUstate(data))
    runs.append([])
    for k in range(3, 6):
        fmu.doStep(k * 1e-3, 1e-3)
        runs[-1].append(fmu.getReal(out))
try:
    fmu.doStep(6e-3, -1.0)
except Exception:
    pass
fmu.freeFMUstate(state); fmu.terminate(); fmu.freeInstance()
print(json.dumps({"size": len(data), "digest": hashlib.sha256(bytes(data)).hexdigest(), "runs": runs, "log": log}))
"""


def _state_session(fmu: Path, tmp_path: Path, **env) -> dict:
    run = subprocess.run([sys.executable, "-c", STATE_SESSION, str(fmu)], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path, env={**os.environ, **env})
    assert run.returncode == 0, (run.stdout + run.stderr)[-3000:]
    return json.loads(run.stdout.splitlines()[-1])


def test_states_and_logs_cross_the_model_process_as_in_the_ordinary_fmu(standalone, fmu_dir, tmp_path):
    """The same outputs, state size and log records as the ordinary FMU, through the shared memory channel;
    and the same state bytes too with a channel of 4096 bytes, smaller than the serialised state (50 kB), which
    then goes through the socket. (A state holds its build's GUID: the ordinary FMUs here are another build.)"""
    ordinary = _state_session(fmu_dir / "SoftLayer.fmu", tmp_path)
    assert ordinary["runs"][0] == ordinary["runs"][1]                  # the restored state steps the same
    assert any("step size must be finite and > 0" in message for _, _, message in ordinary["log"])
    small = 4096
    assert ordinary["size"] > small
    shared = _state_session(standalone / "SoftLayer.fmu", tmp_path)
    assert {k: v for k, v in shared.items() if k != "digest"} == {k: v for k, v in ordinary.items() if k != "digest"}
    assert _state_session(standalone / "SoftLayer.fmu", tmp_path, SOFTROLL_CHANNEL_BYTES=str(small)) == shared
    typo = _state_session(standalone / "SoftLayer.fmu", tmp_path, SOFTROLL_CHANNEL_BYTES="4k")   # not a number
    assert typo["log"][0][2] == ("fmi2Instantiate: SOFTROLL_CHANNEL_BYTES=4k is not a whole number of bytes "
                                 "from 64 to 2147483648; the channel's area is 1048576 bytes")
    assert {**typo, "log": typo["log"][1:]} == shared


def test_the_standalone_controller_serves_its_directional_derivatives(standalone, tmp_path):
    """fmi2GetDirectionalDerivative crosses the model process: the PD law's -kp and -kd."""
    script = r"""
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
folder = extract(sys.argv[1])
md = read_model_description(folder)
vr = {v.name: v.valueReference for v in md.modelVariables}
fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="Controller", instanceName="controller")
fmu.instantiate()
fmu.setReal([vr["kp"], vr["kd"]], [1234.0, 56.0])
fmu.setupExperiment(startTime=0.0); fmu.enterInitializationMode(); fmu.exitInitializationMode()
print(json.dumps(fmu.getDirectionalDerivative([vr["actuator.F"]], [vr["actuator.x"], vr["actuator.v"]], [1.0, 2.0])))
fmu.terminate(); fmu.freeInstance()
"""
    run = subprocess.run([sys.executable, "-c", script, str(standalone / "Controller.fmu")], capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 0, (run.stdout + run.stderr)[-3000:]
    assert json.loads(run.stdout.splitlines()[-1]) == [-1234.0 - 2 * 56.0]


def test_a_model_process_that_dies_is_an_error_of_the_call_not_the_hosts_end(standalone, tmp_path):
    """SIGKILL to the model process between two steps: the next fmi2DoStep is fmi2Error, logged with the
    signal, and the host goes on (its other calls refused the same way)."""
    script = r"""
import os, signal, sys, time
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave
folder = extract(sys.argv[1])
md = read_model_description(folder)
logs = []
fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="Disc", instanceName="disc")
fmu.instantiate(callbacks=None)
fmu.setupExperiment(startTime=0.0); fmu.enterInitializationMode(); fmu.exitInitializationMode()
fmu.doStep(0.0, 1e-3)
children = [int(p) for p in os.listdir("/proc") if p.isdigit()
            and open(f"/proc/{p}/stat").read().split()[3] == str(os.getpid())]
os.kill(children[0], signal.SIGKILL)
time.sleep(0.2)
try:
    fmu.doStep(1e-3, 1e-3)
    print("STEPPED")
except Exception as exc:
    print("REFUSED", exc)
print("ALIVE")
"""
    run = subprocess.run([sys.executable, "-c", script, str(standalone / "Disc.fmu")], capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    output = run.stdout + run.stderr
    assert run.returncode == 0 and "ALIVE" in output, output[-3000:]
    assert "REFUSED" in output and "the model process was killed by signal 9" in output, output[-3000:]


def test_a_standalone_folder_is_never_replaced_by_ordinary_fmus_behind_ones_back(standalone, tmp_path):
    from softroll.build import MANIFEST, BuildError, build_all, ensure_fmus

    size = (standalone / "SoftLayer.fmu").stat().st_size
    assert ensure_fmus(standalone) == standalone                       # up to date: used as it is
    assert (standalone / "SoftLayer.fmu").stat().st_size == size
    copy = tmp_path / "copy"
    shutil.copytree(standalone, copy)
    manifest = json.loads((copy / MANIFEST).read_text())
    manifest["fmus"]["Disc"] = "another source"
    (copy / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(BuildError, match=r"the standalone FMUs in .* rebuild them with softroll build --standalone"):
        ensure_fmus(copy)
    assert (copy / "SoftLayer.fmu").stat().st_size == size
    build_all(copy, log=None)                                          # asked for ordinary FMUs: they replace them
    assert (copy / "SoftLayer.fmu").stat().st_size < size / 10
    assert "standalone" not in json.loads((copy / MANIFEST).read_text())
