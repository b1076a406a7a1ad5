"""The generic master ``cosim/`` (installed as ``softroll.cosim``) imports nothing of softroll's physics
packages, FMU slaves or application: only itself and the ``softroll`` namespace above it, whose ``__init__``
loads nothing until asked. Checked statically on every import statement of every ``cosim/**/*.py`` (function-local ones and dynamic
``importlib.import_module("...")`` / ``__import__("...")`` calls included), and at run time in a fresh
interpreter that imports every cosim module."""
from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

from softroll import cosim
COSIM = Path(cosim.__file__).resolve().parent
#: top-level names of the repository's other folders (as a source checkout could import them)
FORBIDDEN = frozenset({"softlayer", "disc", "controller", "fmu_src", "build_fmu"})


def is_forbidden(module: str) -> bool:
    """Whether the absolute module name is application code: a forbidden top-level name, or a part of
    softroll other than softroll.cosim (the bare ``softroll`` namespace is allowed: cosim lives in it)."""
    parts = module.split(".")
    if parts[0] in FORBIDDEN:
        return True
    return parts[0] == "softroll" and len(parts) > 1 and parts[1] != "cosim"


def _package_of(path: Path, root: Path) -> list[str]:
    """Dotted package of a module file: cosim/algorithms/base.py -> ['softroll', 'cosim', 'algorithms']."""
    parts = ["softroll", root.name, *path.relative_to(root).with_suffix("").parts]
    return parts[:-1]                       # a module's package; for __init__ the package itself


def imported_modules(source: str, package: list[str]) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``source``, a module of ``package``: ``import a.b``,
    ``from a import b`` (also ``a.b``, as b may be a submodule), relative imports resolved against
    ``package``, and ``importlib.import_module`` / ``__import__`` calls with a constant name; anywhere in
    the module, in functions and classes too."""
    found: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:                  # beyond the top-level package: what is left is taken as absolute
                base = package[:max(len(package) - (node.level - 1), 0)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            found.append((node.lineno, module))
            found += [(node.lineno, f"{module}.{alias.name}" if module else alias.name) for alias in node.names]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if name in ("import_module", "__import__"):
                found.append((node.lineno, node.args[0].value))
    return found


def forbidden_imports(source: str, package: list[str]) -> list[tuple[int, str]]:
    return [(line, module) for line, module in imported_modules(source, package)
            if is_forbidden(module)]


def cosim_files() -> list[Path]:
    return sorted(p for p in COSIM.rglob("*.py") if "__pycache__" not in p.parts)


def test_the_checker_finds_every_kind_of_import():
    source = '''
import numpy, softlayer.dynamics as dyn
from softroll.disc import DiscParameters
from . import fmu
from ... import study

def late():
    from softroll.controller import PDGains
    import importlib
    return importlib.import_module("fmu_src.fmi_support"), __import__("softroll.fmus")

class Lazy:
    def method(self):
        from ...fmu_src import disc_slave
'''
    found = forbidden_imports(source, ["softroll", "cosim", "algorithms"])
    assert sorted({m for _, m in found}) == ["fmu_src.fmi_support", "softlayer.dynamics", "softroll.controller",
                                             "softroll.controller.PDGains", "softroll.disc",
                                             "softroll.disc.DiscParameters", "softroll.fmu_src",
                                             "softroll.fmu_src.disc_slave", "softroll.fmus", "softroll.study"]
    lines = {line for line, _ in found}
    assert lines == {2, 3, 5, 8, 10, 14}                   # module level, function-local and in a method
    resolved = {m for _, m in imported_modules(source, ["softroll", "cosim"])}
    assert "softroll.cosim.fmu" in resolved                # relative, resolved
    assert forbidden_imports("from .system import System\nimport fmpy\nfrom softroll import cosim\n",
                             ["softroll", "cosim"]) == []


def test_cosim_files_are_found():
    names = {p.relative_to(COSIM).as_posix() for p in cosim_files()}
    assert {"__init__.py", "fmu.py", "system.py", "master.py", "ssp.py", "osp.py", "algorithms/__init__.py",
            "algorithms/energy.py"} <= names


@pytest.mark.parametrize("path", cosim_files(), ids=lambda p: p.relative_to(COSIM).as_posix())
def test_cosim_module_imports_nothing_of_the_application(path):
    found = forbidden_imports(path.read_text(encoding="utf-8"), _package_of(path, COSIM))
    assert found == [], f"{path.relative_to(COSIM.parent)} imports " + ", ".join(f"{m} (line {n})" for n, m in found)


def test_importing_every_cosim_module_loads_none_of_the_application():
    script = f"""
import json, pkgutil, sys, importlib
from softroll import cosim
for info in pkgutil.walk_packages(cosim.__path__, "softroll.cosim."):
    importlib.import_module(info.name)
forbidden = set({sorted(FORBIDDEN)!r})
print(json.dumps(sorted(name for name in sys.modules if name.split(".")[0] in forbidden
                        or (name.startswith("softroll.") and not name.startswith("softroll.cosim")))))
"""
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                         cwd=COSIM.parent)
    assert run.returncode == 0, run.stderr[-2000:]
    assert json.loads(run.stdout.splitlines()[-1]) == []
