"""The compiled kernel is built for CPython's stable ABI: the one build this interpreter loads also loads, and
computes the same contact law bit for bit, in CPython 3.12 and 3.13; and where it cannot load, the fallback's
warning names why.

The other interpreters need neither numpy nor scipy here: the child gives the kernel stand-in LAPACK capsules
(``evaluate`` calls no LAPACK) and array.array buffers. Each interpreter that is absent is skipped, with its name.
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from softroll.softlayer import ContactParameters, kernel

from pythons import interpreter
from test_kernel import R, _random_problem

compiled = pytest.mark.skipif(kernel.compiled is None, reason=f"the compiled kernel is not in use: {kernel.REASON}")

#: the child: stand-in scipy.linalg.cython_lapack, the kernel loaded from its file, evaluate on the arguments
CHILD = r"""
import array, ctypes, importlib.util, json, sys, types
new_capsule = ctypes.pythonapi.PyCapsule_New
new_capsule.restype, new_capsule.argtypes = ctypes.py_object, (ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p)
NAME, TARGET = b"stand-in", ctypes.c_int(0)
lapack = types.ModuleType("scipy.linalg.cython_lapack")
lapack.__pyx_capi__ = {f: new_capsule(ctypes.addressof(TARGET), NAME, None)
                       for f in ("dgetrf", "dgetrs", "dgbtrf", "dgbtrs", "dpbtrf")}
sys.modules.update({"scipy": types.ModuleType("scipy"), "scipy.linalg": types.ModuleType("scipy.linalg"),
                    "scipy.linalg.cython_lapack": lapack})
spec = importlib.util.spec_from_file_location("_kernel", sys.argv[1])
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
given = json.load(sys.stdin)
args = {name: array.array(code, values) for name, (code, values) in given["arrays"].items()}
module.evaluate({**given["numbers"], **args})
print(json.dumps({name: args[name].tolist() for name in given["outputs"]}))
"""


def _evaluate_arguments():
    """evaluate's arguments of a random interface, as numpy arrays, and the names of its outputs."""
    step, disc, compliance, modes, u0 = _random_problem(np.random.default_rng(7), 9, 0)
    contact = ContactParameters(r_normal=1e4, r_tangential=5e3)
    out = kernel.KernelContact(len(step.X0))
    arrays = {**kernel._law_arrays(step, disc, modes), **out.arguments(), "u": np.ascontiguousarray(u0, float),
              "z": np.zeros(0)}
    return kernel._law_numbers(contact, R, step, disc), arrays, list(out.arguments())


@compiled
def test_the_kernel_is_built_for_the_stable_abi():
    assert Path(kernel.compiled.__file__).name == "_kernel.abi3.so", kernel.compiled.__file__


@compiled
@pytest.mark.parametrize("version", ["3.12", "3.13"])
def test_one_build_loads_and_computes_the_same_in_another_python(version):
    python = interpreter(version)
    if python is None:
        pytest.skip(f"no CPython {version} on PATH or in pyenv")
    numbers, arrays, outputs = _evaluate_arguments()
    given = {"numbers": numbers, "outputs": outputs,
             "arrays": {name: ("B" if a.dtype == bool else "d", a.astype(np.uint8 if a.dtype == bool else float)
                               .ravel().tolist()) for name, a in arrays.items()}}
    run = subprocess.run([python, "-I", "-c", CHILD, kernel.compiled.__file__], input=json.dumps(given),
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr[-2000:]
    theirs = json.loads(run.stdout)
    kernel.compiled.evaluate({**numbers, **arrays})
    for name in outputs:
        ours = arrays[name].astype(float).ravel().tolist()
        assert theirs[name] == ours, name                  # the same binary: the same bits


@pytest.mark.parametrize("files, expected", [
    ([], "softlayer._kernel is not built (no C compiler at install time?)"),
    (["_kernel.cpython-39-x86_64-linux-gnu.so"], "softlayer._kernel is built only for another Python "
                                                 "(_kernel.cpython-39-x86_64-linux-gnu.so), not for CPython 3."),
    (["_kernel.abi3.so"], "softlayer._kernel (_kernel.abi3.so) does not load in CPython 3.")])
def test_the_fallback_names_why_the_kernel_does_not_load(tmp_path, files, expected):
    """The warning's cause, from the builds beside the sources: none, only another interpreter's, or one that
    this interpreter should load (then the loader's own error), never Python's "circular import" guess."""
    for name in files:
        (tmp_path / name).write_bytes(b"")
    reason = kernel._import_failure(ImportError("cannot import name '_kernel' (most likely due to a circular "
                                                "import)"), tmp_path)
    assert reason.startswith(expected), reason
    assert ("circular import" in reason) == (files == ["_kernel.abi3.so"]), reason
