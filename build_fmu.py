"""Build the softroll FMUs and system files: ``python build_fmu.py [--out DIR] [--force]``.

A thin entry point over :func:`softroll.build.build_all`; ``softroll build`` does the same.
"""
import sys

from softroll.build import main

if __name__ == "__main__":
    sys.exit(main())
