"""Which implementation of the layer step runs: the compiled kernel or numpy.

``softlayer/_kernel.c`` (built by ``pip install`` as ``softlayer._kernel``, optional) takes a layer step in one
call (``LayerIntegrator._advance_compiled``), and the interface solve, the frozen-mode Newton solve, the contact
law and the banded solves of the rest; the numpy code (``_advance_numpy``, ``interface._solve_interface_numpy``,
``interface._newton_numpy``, ``contact.evaluate_contact``) is the specification the kernel is tested against.
Both give the same results to round-off.

The compiled kernel runs when it is built from the ``_kernel.c`` beside it (its SHA-256, compiled in, is checked
at import); ``SOFTLAYER_KERNEL=numpy`` in the environment (read at import)
selects numpy anyway (``compiled`` or unset: the default; any other value is warned about). ``NAME`` says which
runs, ``REASON`` why numpy runs where it does.
"""
from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path

__all__ = ["NAME", "REASON", "compiled"]

compiled = None
_CHOICE = os.environ.get("SOFTLAYER_KERNEL", "").strip().lower()
if _CHOICE not in ("", "compiled", "numpy"):
    warnings.warn(f"SOFTLAYER_KERNEL must be 'numpy' or 'compiled' (or unset), got {_CHOICE!r}: the compiled "
                  "kernel runs where it is built", RuntimeWarning, stacklevel=2)
if _CHOICE == "numpy":
    REASON = "SOFTLAYER_KERNEL=numpy"
else:
    try:
        from . import _kernel as compiled
        REASON = ""
    except ImportError as exc:          # not built (no C compiler at install time) or built for another Python
        REASON = f"softlayer._kernel is not built ({exc}); reinstall with a C compiler (pip install -e .)"
    else:
        # a kernel built from another _kernel.c (sources updated, the extension not rebuilt) may read its arguments
        # otherwise than this code passes them: it does not run
        _source = Path(__file__).with_name("_kernel.c")
        _built = getattr(compiled, "SOURCE_SHA256", "")
        if _built and _source.is_file() and _built != hashlib.sha256(_source.read_bytes()).hexdigest():
            compiled = None
            REASON = (f"softlayer._kernel was built from another {_source.name} than the one beside it "
                      "(rebuild it: pip install -e .)")
    if REASON:
        warnings.warn(f"{REASON}: the contact solve runs on numpy, several times slower", RuntimeWarning,
                      stacklevel=2)

#: "compiled" or "numpy"
NAME = "numpy" if compiled is None else "compiled"
