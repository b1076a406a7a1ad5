"""softroll, the application: the paper's scenarios, the monolithic reference, the reference and FMU runs,
the cache, comparison, convergence study, parameter studies, figures, report and the ``softroll`` command line.

The physics lives in ``softlayer``, ``disc`` and ``controller``; the FMUs' slaves in ``fmu_src``; the generic
co-simulation master in ``cosim``. Typical use::

    from softroll import RollConfig, run_cosim, run_reference, compare
    errors = compare(run_cosim(RollConfig(stop_time=0.5)), run_reference(RollConfig(stop_time=0.5)))
"""
from .compare import ERROR_KEYS, compare
from .results import RollResult, SettleResult, Snapshot, Table1Result, Table1Row
from .run_cosim import algorithm_for, run_cosim
from .run_reference import run_reference
from .scenarios import RollConfig, SettleConfig, Table1Config
from .settle import run_settle
from .study import Study
from .study import run as run_study
from .table1 import run_table1

__all__ = ["ERROR_KEYS", "RollConfig", "RollResult", "SettleConfig", "SettleResult", "Snapshot", "Study",
           "Table1Config", "Table1Result", "Table1Row", "algorithm_for", "compare", "run_cosim", "run_reference",
           "run_settle", "run_study", "run_table1"]
