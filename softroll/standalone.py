"""Standalone FMUs: each carries the runtime it needs, and its model runs in a process of its own.

``softroll build --standalone`` turns each ordinary FMU into one that runs on a Linux x86-64 machine without
Python, and in any host whatever the host's own Python (fmpy under 3.12 or 3.13, libcosim, OMSimulator, a C
host). The choice, and why:

* **The model in a child process** (``fmu_src/native/softroll_proxy.c``, the FMU's binary): a process has
  one CPython, so an interpreter carried in the FMU cannot run inside a host that has its own (numpy's
  extension modules bind to the first Python's symbols), and numpy and scipy exist per CPython version. In
  a process of its own, the FMU's interpreter is the only one, and a crash of the model is not the host's.
  The process (``fmu_src/native/softroll_server.c``, a small C program) serves the FMI calls through the
  FMU's ordinary binary, softroll's native loader, which starts the carried interpreter: the model behaves
  exactly as in the ordinary FMU. The calls travel through shared memory (``softroll_channel.h``), about a
  microsecond a round trip, so a small model's step costs little more than in the ordinary FMU.
* **The runtime** (``resources/runtime``): the building CPython's libpython, the standard-library modules
  and the parts of numpy and scipy that a scripted session of the FMU imports (``softroll_server --probe``:
  instantiate, initialise, step, read everything, save, restore and serialise the state, a refused call),
  with the ``.py`` files beside them, the packages' bundled shared libraries and the shared libraries they
  need that are not the C library's own; bytecode is compiled with unchecked hashes, so that a fresh
  extraction starts without compiling.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path
from typing import Callable, Optional

from softroll.fmu_src import native

from .build import BuildError

__all__ = ["RUNTIME", "StandaloneError", "build_standalone", "check_can_build", "runtime_files"]

#: the runtime's folder in the FMU's resources
RUNTIME = "runtime"
SERVER = Path(native.__file__).with_name("softroll_server.c")
PROXY = Path(native.__file__).with_name("softroll_proxy.c")
#: the model process's executable in the runtime
SERVER_BINARY = "bin/softroll_server"
#: the C library's own shared objects: every Linux has them, so a runtime does not carry them
_SYSTEM_LIBS = ("linux-vdso", "libc.so", "libm.so", "libpthread.so", "libdl.so", "librt.so", "libutil.so",
                "ld-linux", "libresolv.so", "libcrypt.so")
#: standard-library packages imported by name at run time (codecs look encodings up), carried whole
_WHOLE = ("encodings",)


class StandaloneError(BuildError):
    """A standalone FMU could not be built: the message says which step and why."""


def check_can_build() -> None:
    """StandaloneError, before any work, where this machine cannot build standalone FMUs: not Linux x86-64, no
    C compiler (their binary and the model's loader are compiled), or a Python without a shared libpython."""
    if not (sys.platform.startswith("linux") and os.uname().machine in ("x86_64", "AMD64")):
        raise StandaloneError(f"standalone FMUs are built for Linux x86-64 only, this is {sys.platform} "
                              f"{os.uname().machine}")
    if native.find_compiler() is None:
        raise StandaloneError("no C compiler ($CC, cc, gcc, clang): a standalone FMU's binaries are compiled")
    if not native.runtime_info()["libpython"]:
        raise StandaloneError("this Python has no shared libpython (--enable-shared): a standalone FMU carries one")


def _run(cmd: list[str], what: str, **kwargs) -> subprocess.CompletedProcess:
    run = subprocess.run(cmd, capture_output=True, text=True, **kwargs)
    if run.returncode != 0:
        raise StandaloneError(f"{what} failed (exit {run.returncode}):\n{(run.stdout + run.stderr)[-3000:]}")
    return run


def _probe(folder: Path, server: Path) -> list[Path]:
    """The files of every module a scripted session of the ordinary FMU extracted in ``folder`` imports, run
    by the model process ``server`` as it serves a standalone FMU (with this interpreter, as recorded in the
    ordinary FMU)."""
    from xml.etree import ElementTree

    root = ElementTree.parse(folder / "modelDescription.xml").getroot()
    identifier = root.find("CoSimulation").get("modelIdentifier")
    refs: dict[str, list[str]] = {"Real": [], "Integer": [], "Boolean": [], "String": []}
    for variable in root.iter("ScalarVariable"):
        refs[next(iter(variable)).tag].append(variable.get("valueReference"))
    out = folder.parent / "modules.txt"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "SOFTROLL_"))}
    env["PYTHONNOUSERSITE"] = "1"
    _run([str(server), "--probe", str(folder / native.PLATFORM_DIR / f"{identifier}.so"),
          (folder / "resources").resolve().as_uri(), root.get("guid"), str(out),
          *(",".join(refs[kind]) for kind in ("Real", "Integer", "Boolean", "String"))],
         "the probe session", timeout=600, cwd=folder.parent, env=env)
    return [Path(line) for line in out.read_text().splitlines() if line]


def _shared_deps(binary: Path) -> list[Path]:
    """The shared libraries ``binary`` needs that are not the C library's own (from ldd)."""
    run = subprocess.run(["ldd", str(binary)], capture_output=True, text=True)
    found = []
    for line in run.stdout.splitlines():
        parts = line.split("=>")
        if len(parts) == 2 and parts[1].strip().startswith("/"):
            path = Path(parts[1].split()[0])
            if not path.name.startswith(_SYSTEM_LIBS):
                found.append(path)
    return found


def runtime_files(modules: list[Path]) -> dict[str, Path]:
    """Path in ``resources/runtime`` -> source file, for an interpreter that runs the modules ``modules``."""
    version = "python%d.%d" % sys.version_info[:2]
    stdlib = Path(sysconfig.get_paths()["stdlib"]).resolve()
    sites = {Path(p).resolve() for p in (sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"])}
    libpython = native.runtime_info()["libpython"]
    if not libpython:
        raise StandaloneError("this Python has no shared libpython: a standalone FMU needs one")
    files: dict[str, Path] = {f"lib/{Path(libpython).name}": Path(libpython).resolve()}
    folders: set[Path] = set()
    for module in modules:
        module = module.resolve()
        if stdlib in module.parents and not any(s in module.parents for s in sites):
            files[f"lib/{version}/{module.relative_to(stdlib).as_posix()}"] = module
        else:
            site = next((s for s in sites if s in module.parents), None)
            if site is None:
                continue                    # the FMU's own resources, the server: already in the FMU
            files[f"lib/{version}/site-packages/{module.relative_to(site).as_posix()}"] = module
            if module.parent != site:
                folders.add(module.parent)
            top = site / module.relative_to(site).parts[0]
            for libs in site.glob(f"{top.name}.libs"):      # numpy.libs, scipy.libs: the packages' own BLAS
                for lib in libs.iterdir():
                    files[f"lib/{version}/site-packages/{libs.name}/{lib.name}"] = lib
    for folder in folders:                  # the .py beside an imported module (imports a session did not reach)
        site = next(s for s in sites if s in folder.parents)
        for py in folder.glob("*.py"):
            files.setdefault(f"lib/{version}/site-packages/{py.relative_to(site).as_posix()}", py)
    for name in _WHOLE:
        for py in (stdlib / name).rglob("*.py"):
            files.setdefault(f"lib/{version}/{py.relative_to(stdlib).as_posix()}", py)
    files.setdefault(f"lib/{version}/os.py", stdlib / "os.py")            # the interpreter's landmarks
    for name, source in list(files.items()):
        if source.suffix == ".so" or ".so." in source.name:
            for dep in _shared_deps(source):
                if "site-packages" not in dep.parts:
                    files.setdefault(f"lib/{dep.name}", dep)
    return files


def build_standalone(ordinary: Path, target: Path, log: Optional[Callable[[str], None]] = None) -> Path:
    """Write at ``target`` the standalone FMU of the ordinary FMU ``ordinary`` (built by this interpreter)."""
    with zipfile.ZipFile(ordinary) as fmu:
        md = fmu.read("modelDescription.xml").decode()
    identifier = md.split('modelIdentifier="', 1)[1].split('"', 1)[0]
    with tempfile.TemporaryDirectory(prefix="softroll_standalone_") as tmp:
        folder = Path(tmp) / "fmu"
        with zipfile.ZipFile(ordinary) as fmu:
            fmu.extractall(folder)
        runtime = folder / "resources" / RUNTIME
        server = compile_server(runtime / SERVER_BINARY)
        modules = _probe(folder, server)
        for name, source in runtime_files(modules).items():
            (runtime / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, runtime / name)
        (runtime / "lib" / ("python%d.%d" % sys.version_info[:2]) / "lib-dynload").mkdir(parents=True, exist_ok=True)
        strip = shutil.which("strip")
        for lib in (runtime / "lib").glob("libpython*"):
            if strip:
                _run([strip, "--strip-unneeded", str(lib)], f"strip {lib.name}")
        _run([sys.executable, "-m", "compileall", "-q", "-j", "0", "--invalidation-mode", "unchecked-hash",
              str(runtime / "lib")], "compiling the runtime's bytecode")
        binary = folder / native.PLATFORM_DIR / f"{identifier}.so"
        shutil.move(str(binary), runtime / f"{identifier}.so")          # the ordinary binary: the model's
        (folder / "resources" / native.RUNTIME_FILE).write_text(
            "# standalone FMU: the model runs in its own process, on the interpreter in resources/runtime\n"
            "version=%d.%d\n" % sys.version_info[:2])
        compile_proxy(binary, identifier, Path(native.runtime_info()["libpython"]).name)
        shutil.rmtree(folder / "binaries" / "win64", ignore_errors=True)    # pythonfmu's, not standalone
        part = target.with_name(target.name + ".part")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as fmu:
            for path in sorted(folder.rglob("*")):
                if path.is_file():
                    info = zipfile.ZipInfo.from_file(path, path.relative_to(folder).as_posix())
                    info.compress_type = zipfile.ZIP_DEFLATED
                    with open(path, "rb") as f:
                        fmu.writestr(info, f.read())
        os.replace(part, target)
    if log:
        log(f"built {target} (standalone, {target.stat().st_size / 1e6:.1f} MB)")
    return target


def _compile(what: str, out_path: Path, args: list[str]) -> Path:
    cc = native.find_compiler()
    if cc is None:
        raise StandaloneError(f"no C compiler ($CC, cc, gcc, clang): {what} is compiled")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    _run([*cc, "-O2", *args, "-o", str(out_path)], f"compiling {what}")
    return out_path


def compile_proxy(out_path: Path, identifier: str, libpython_name: str) -> Path:
    """Compile ``softroll_proxy.c`` into ``out_path`` for the model ``identifier``, whose runtime carries the
    libpython ``libpython_name``."""
    return _compile("the standalone binary", out_path, [
        "-shared", "-fPIC", "-fvisibility=hidden", f"-DSOFTROLL_MODEL_IDENTIFIER=\"{identifier}\"",
        f"-DSOFTROLL_LIBPYTHON_NAME=\"{libpython_name}\"", f"-Wl,-soname,{identifier}.so", str(PROXY)])


def compile_server(out_path: Path) -> Path:
    """Compile ``softroll_server.c``, the model process, into the executable ``out_path``."""
    return _compile("the model process", out_path, [str(SERVER), "-ldl"])
