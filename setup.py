"""The compiled part of softroll: softlayer's contact kernel (``softlayer/_kernel.c``), a CPython extension.

It is built against CPython's stable ABI (``Py_LIMITED_API``, 3.11 on: ``_kernel.abi3.so``), so that one build
loads in every CPython from 3.11. It is optional: where no C compiler is found the build goes on without it,
and softlayer runs its numpy contact solver instead (the same arithmetic, several times slower;
``softlayer.kernel`` says which one runs).
``SOFTLAYER_KERNEL_REQUIRED=1`` makes a failed compile fail the build (CI's checked builds, ``.ci/sanitize``).
Everything else about the project is in pyproject.toml.
"""
import hashlib
import os
from pathlib import Path

from setuptools import Extension, setup

SOURCE = "softlayer/_kernel.c"
#: the source's digest, compiled in: softlayer.kernel runs the kernel only where it matches the _kernel.c beside it
DIGEST = hashlib.sha256((Path(__file__).resolve().parent / SOURCE).read_bytes()).hexdigest()

#: the stable ABI of CPython 3.11, whose limited API has the buffer protocol: one build serves 3.11 and later
LIMITED_API = "0x030B0000"

setup(ext_modules=[Extension("softroll.softlayer._kernel", [SOURCE], optional=os.environ.get("SOFTLAYER_KERNEL_REQUIRED") != "1",
                             extra_compile_args=["-O2", "-std=c11"], py_limited_api=True,
                             define_macros=[("SOFTLAYER_KERNEL_SOURCE", f'"{DIGEST}"'), ("Py_LIMITED_API", LIMITED_API)])],
      options={"bdist_wheel": {"py_limited_api": "cp311"}})
