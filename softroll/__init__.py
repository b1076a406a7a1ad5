"""softroll, the application: the paper's scenarios, the monolithic reference, the reference and FMU runs,
the cache, comparison, convergence study, parameter studies, figures, report and the ``softroll`` command line.

It is the one name softroll installs. Its components are subpackages: the physics in ``softroll.softlayer``,
``softroll.disc`` and ``softroll.controller``, the FMUs' slaves in ``softroll.fmu_src`` and the generic
co-simulation master in ``softroll.cosim``. In the repository they are the folders beside ``softroll/``; an
installed softroll has them inside it (pyproject's ``package-dir``). Typical use::

    from softroll import RollConfig, run_cosim, run_reference, compare
    errors = compare(run_cosim(RollConfig(stop_time=0.5)), run_reference(RollConfig(stop_time=0.5)))

The names below are imported when first used, so that ``import softroll.disc`` loads the disc and nothing more.
"""
import sys
import types
from importlib import import_module
from pathlib import Path

#: the components, folders beside softroll/ in a source checkout
COMPONENTS = ("softlayer", "disc", "controller", "cosim", "fmu_src")

_HERE = Path(__file__).resolve().parent
if not (_HERE / "softlayer").is_dir() and (_HERE.parent / "softlayer" / "__init__.py").is_file():
    __path__.append(str(_HERE.parent))      # a checkout: its softroll.softlayer is its own softlayer/

_EXPORTS = {"ERROR_KEYS": "compare", "compare": "compare", "RollResult": "results", "SettleResult": "results",
            "Snapshot": "results", "Table1Result": "results", "Table1Row": "results", "algorithm_for": "run_cosim",
            "run_cosim": "run_cosim", "run_reference": "run_reference", "RollConfig": "scenarios",
            "SettleConfig": "scenarios", "Table1Config": "scenarios", "run_settle": "settle", "Study": "study",
            "run_study": "study", "run_table1": "table1"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'softroll' has no attribute {name!r}")
    module = import_module(f".{_EXPORTS[name]}", __name__)
    value = getattr(module, "run" if name == "run_study" else name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


#: exported functions named as the module they live in (softroll.compare is compare.compare)
_SHADOWED = frozenset(name for name, module in _EXPORTS.items() if name == module)


class _Package(types.ModuleType):
    """softroll itself: the import system binds a loaded submodule to its name in its package, which would
    hide the function of that name; here the function stays (``from softroll.compare import ...`` still
    reaches the module)."""

    def __setattr__(self, name, value):
        if name in _SHADOWED and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
