"""``python -m softroll``: the ``softroll`` command line (:mod:`softroll.cli`)."""
import sys

from .cli import main

sys.exit(main())
