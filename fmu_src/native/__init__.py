"""softroll's native FMI 2.0 binary for pythonfmu FMUs (standard library only).

pythonfmu 0.7.0's ``binaries/linux64/<modelIdentifier>.so`` needs libpython preloaded plus PYTHONHOME and
PYTHONPATH in a C host, and crashes it at exit (its exit handler finalises Python from a thread, then its
library destructor writes to the destroyed state). ``softroll_fmi2.c`` replaces it with the same slave API:
it loads libpython itself (or uses the process's Python), starts one interpreter per process shared by
all FMUs and never finalises it. ``install(fmu)`` compiles it and swaps it into a built FMU, together with
``resources/softroll_python.txt``, the interpreter it was built with (``runtime_info()``).
"""
from __future__ import annotations

import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
import warnings
import zipfile
from pathlib import Path
from typing import Optional, Union
from xml.etree import ElementTree as ET

__all__ = ["HEADER", "SOURCE", "RUNTIME_FILE", "runtime_info", "runtime_text", "find_compiler", "compile_loader", "install"]

SOURCE = Path(__file__).with_name("softroll_fmi2.c")
#: what the loader and the standalone FMUs' proxy share, included by both
HEADER = Path(__file__).with_name("softroll_native.h")
RUNTIME_FILE = "softroll_python.txt"        # in the FMU's resources/; name fixed in softroll_fmi2.c
PLATFORM_DIR = "binaries/linux64"


def _libpython() -> Optional[str]:
    """This interpreter's shared libpython (LIBDIR/INSTSONAME), None for a static build."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return None
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        for folder in (sysconfig.get_config_var("LIBDIR"), os.path.join(sys.base_prefix, "lib")):
            if name and folder and os.path.isfile(os.path.join(folder, name)):
                return os.path.join(folder, name)
    return None


def runtime_info() -> dict:
    """What the loader records of the current interpreter: ``libpython`` (path or None), ``home``
    (PYTHONHOME: sys.base_prefix, ``prefix:exec_prefix`` if they differ), ``version`` ("3.11") and
    ``paths``, the sys.path entries that are site-packages (or dist-packages) folders."""
    home = sys.base_prefix if sys.base_prefix == sys.base_exec_prefix else f"{sys.base_prefix}:{sys.base_exec_prefix}"
    paths = [os.path.abspath(p) for p in sys.path
             if p and {"site-packages", "dist-packages"} & set(Path(p).parts) and os.path.isdir(p)]
    return {"libpython": _libpython(), "home": home, "version": "%d.%d" % sys.version_info[:2],
            "paths": list(dict.fromkeys(paths))}


def runtime_text(info: Optional[dict] = None) -> str:
    """``resources/softroll_python.txt``: key=value lines, one ``path=`` line per sys.path entry."""
    info = runtime_info() if info is None else info
    lines = ["# Python of softroll's native FMI loader; SOFTROLL_LIBPYTHON, SOFTROLL_PYTHONHOME and "
             "SOFTROLL_PYTHONPATH (':'-separated) override",
             f"libpython={info['libpython'] or ''}", f"home={info['home']}", f"version={info['version']}"]
    return "\n".join(lines + [f"path={p}" for p in info["paths"]]) + "\n"


def find_compiler() -> Optional[list[str]]:
    """The C compiler command: $CC (may carry arguments) if found, else cc, gcc or clang on PATH; None if
    there is none."""
    for cc in [shlex.split(os.environ["CC"])] if os.environ.get("CC", "").strip() else [["cc"], ["gcc"], ["clang"]]:
        found = shutil.which(cc[0])
        if found:
            return [found, *cc[1:]]
    return None


def compile_loader(out_path: Union[str, Path], model_identifier: str) -> Optional[Path]:
    """Compile ``softroll_fmi2.c`` into ``out_path`` (soname ``<model_identifier>.so``); None without a C
    compiler. Raises RuntimeError if the compiler fails."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", model_identifier):
        raise ValueError(f"model identifier must be a C identifier, got {model_identifier!r}")
    cc = find_compiler()
    if cc is None:
        return None
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    cmd = [*cc, "-O2", "-shared", "-fPIC", "-fvisibility=hidden", "-pthread",
           f"-DSOFTROLL_MODEL_IDENTIFIER=\"{model_identifier}\"", f"-Wl,-soname,{model_identifier}.so",
           "-o", str(out_path), str(SOURCE), "-ldl"]
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0 or not out_path.is_file():
        raise RuntimeError(f"compiling {SOURCE.name} failed (exit {run.returncode}): {' '.join(cmd)}\n{run.stderr}")
    return out_path


def _model_identifier(fmu: zipfile.ZipFile) -> str:
    node = ET.fromstring(fmu.read("modelDescription.xml")).find("CoSimulation")
    if node is None or not node.get("modelIdentifier"):
        raise ValueError(f"{fmu.filename}: modelDescription.xml has no CoSimulation modelIdentifier")
    return node.get("modelIdentifier")


def provide_directional_derivative(model_description: bytes) -> bytes:
    """``model_description`` (modelDescription.xml) with ``providesDirectionalDerivative="true"`` on its
    ``<CoSimulation>`` element."""
    text = model_description.decode("utf-8")
    text = re.sub(r'\s+providesDirectionalDerivative="[^"]*"', "", text, count=1)
    text, n = re.subn(r"<CoSimulation\b", '<CoSimulation providesDirectionalDerivative="true"', text, count=1)
    if n != 1:
        raise ValueError("modelDescription.xml has no <CoSimulation> element")
    return text.encode("utf-8")


def install(fmu_path: Union[str, Path]) -> bool:
    """Rewrite the FMU (zip) in place: ``binaries/linux64/<modelIdentifier>.so`` becomes the compiled
    loader, ``resources/softroll_python.txt`` records this interpreter, and the model description says
    ``providesDirectionalDerivative="true"`` (the loader serves ``fmi2GetDirectionalDerivative``, pythonfmu's
    binary does not). Returns False, with a one-line warning, and leaves the FMU untouched where it cannot:
    not Linux x86-64, or no C compiler."""
    fmu_path = Path(fmu_path)
    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        warnings.warn(f"{fmu_path.name}: native FMI loader is for linux64 only (this is {sys.platform} "
                      f"{platform.machine()}); keeping pythonfmu's binary", RuntimeWarning, stacklevel=2)
        return False
    with zipfile.ZipFile(fmu_path) as fmu:
        identifier = _model_identifier(fmu)
    binary, runtime = f"{PLATFORM_DIR}/{identifier}.so", f"resources/{RUNTIME_FILE}"
    with tempfile.TemporaryDirectory(prefix="softroll_native_") as tmp:
        loader = compile_loader(Path(tmp) / f"{identifier}.so", identifier)
        if loader is None:
            warnings.warn(f"{fmu_path.name}: no C compiler ($CC, cc, gcc, clang) found; keeping pythonfmu's "
                          "binary, which needs LD_PRELOAD in C hosts and may crash them at exit",
                          RuntimeWarning, stacklevel=2)
            return False
        rewritten = fmu_path.with_name(fmu_path.name + ".native.tmp")
        try:
            with zipfile.ZipFile(fmu_path) as src, zipfile.ZipFile(rewritten, "w", zipfile.ZIP_DEFLATED) as dst:
                for item in src.infolist():
                    if item.filename == "modelDescription.xml":
                        dst.writestr(item, provide_directional_derivative(src.read(item)))
                    elif item.filename not in (binary, runtime):
                        dst.writestr(item, src.read(item))
                entry = zipfile.ZipInfo(binary, time.localtime()[:6])
                entry.compress_type, entry.external_attr = zipfile.ZIP_DEFLATED, 0o755 << 16
                dst.writestr(entry, loader.read_bytes())
                dst.writestr(runtime, runtime_text())
            os.replace(rewritten, fmu_path)
        finally:
            rewritten.unlink(missing_ok=True)
    return True
