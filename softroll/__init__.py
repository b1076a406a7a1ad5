"""softroll, the application: the paper's scenarios, the monolithic reference, the reference and FMU runs,
the cache, comparison, convergence study, parameter studies, figures, report and the ``softroll`` command line.

The physics lives in ``softlayer``, ``disc`` and ``controller``; the FMUs' slaves in ``fmu_src``; the generic
co-simulation master in ``cosim``. Typical use::

    from softroll import RollConfig, run_cosim, run_reference, compare
    errors = compare(run_cosim(RollConfig(stop_time=0.5)), run_reference(RollConfig(stop_time=0.5)))

The names below are imported on first use (PEP 562), so that ``import softroll`` and the CLI start fast.
"""
from __future__ import annotations

import importlib

#: public name -> the module that defines it
_EXPORTS = {
    "ERROR_KEYS": ".compare", "compare": ".compare",
    "RollResult": ".results", "SettleResult": ".results", "Snapshot": ".results", "Table1Result": ".results",
    "Table1Row": ".results",
    "algorithm_for": ".run_cosim", "run_cosim": ".run_cosim",
    "run_reference": ".run_reference",
    "RollConfig": ".scenarios", "SettleConfig": ".scenarios", "Table1Config": ".scenarios",
    "run_settle": ".settle",
    "run_table1": ".table1",
    "Study": ".study", "run_study": ".study",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'softroll' has no attribute {name!r}")
    module = importlib.import_module(_EXPORTS[name], __name__)
    value = getattr(module, "run" if name == "run_study" else name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
