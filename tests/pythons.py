"""Other CPython versions for the tests that run softroll's builds in them: found in pyenv's versions or on
PATH (a test that needs one skips, naming it, where it is absent)."""
from __future__ import annotations

import glob
import os
import shutil
import subprocess


def interpreter(version: str) -> str | None:
    """CPython ``version`` ("3.12"), from pyenv's versions or PATH, that runs and is that version; or None."""
    root = os.environ.get("PYENV_ROOT", os.path.expanduser("~/.pyenv"))
    candidates = [*sorted(glob.glob(os.path.join(root, "versions", f"{version}.*", "bin", "python")), reverse=True),
                  shutil.which(f"python{version}")]
    for candidate in filter(None, candidates):
        try:
            run = subprocess.run([candidate, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                                 capture_output=True, text=True, timeout=30)
        except OSError:
            continue
        if run.returncode == 0 and run.stdout.strip() == version:
            return candidate
    return None
