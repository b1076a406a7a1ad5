"""The compiled part of softroll: softlayer's contact kernel (``softlayer/_kernel.c``), a CPython extension.

It is optional: where no C compiler is found the build goes on without it, and softlayer runs its numpy
contact solver instead (the same arithmetic, several times slower; ``softlayer.kernel`` says which one runs).
Everything else about the project is in pyproject.toml.
"""
from setuptools import Extension, setup

setup(ext_modules=[Extension("softlayer._kernel", ["softlayer/_kernel.c"], optional=True,
                             extra_compile_args=["-O2", "-std=c99"])])
