"""The oscillator systems of the test FMUs next to this file and their exact solutions. The FMUs themselves
are built once per session by the ``fmus`` fixture of ``tests/conftest.py``.

The exact solutions come from the matrix exponential of the linear ODE of the monolithic model, so they are
independent of the FMUs and of the master.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.linalg import expm

from softroll.cosim import System

# -- one mass on a spring-damper to ground: m x'' = -k x - d x' ------------------------------------------
M, K, D, X0 = 1.0, 100.0, 0.5, 0.1  # kg, N/m, N s/m, m


def oscillator(fmus: dict[str, Path], m: float = M, k: float = K, d: float = D, x0: float = X0) -> System:
    """Mass (flow side) bonded to a spring-damper grounded at its end b (effort side); bond ``a``."""
    s = System("oscillator")
    s.add_component("mass", fmus["PointMass"], {"m": m, "x0": x0})
    s.add_component("spring", fmus["SpringDamper"], {"k": k, "d": d, "s0": x0})
    s.add_bond("a", effort=("spring.F_a", "mass.F"), flow=("mass.v", "spring.v_a"))
    return s


def oscillator_exact(t: np.ndarray, m: float = M, k: float = K, d: float = D, x0: float = X0) -> np.ndarray:
    """Exact (x [m], v [m/s]) at times ``t`` [s], shape (len(t), 2)."""
    a = np.array([[0.0, 1.0], [-k / m, -d / m]])
    return np.array([expm(a * ti) @ np.array([x0, 0.0]) for ti in np.atleast_1d(t)])


# -- two masses joined by a spring-damper: bonds ``a`` (mass1) and ``b`` (mass2) -------------------------
TWO = dict(m1=1.0, m2=2.0, k=200.0, d=1.0, x1=0.2, x2=0.0, v1=0.0, v2=0.3, s0=0.05)


def two_body(fmus: dict[str, Path], p: dict = TWO) -> System:
    s = System("two_body")
    s.add_component("mass1", fmus["PointMass"], {"m": p["m1"], "x0": p["x1"], "v0": p["v1"]})
    s.add_component("mass2", fmus["PointMass"], {"m": p["m2"], "x0": p["x2"], "v0": p["v2"]})
    s.add_component("spring", fmus["SpringDamper"], {"k": p["k"], "d": p["d"], "s0": p["s0"]})
    s.add_bond("a", effort=("spring.F_a", "mass1.F"), flow=("mass1.v", "spring.v_a"))
    s.add_bond("b", effort=("spring.F_b", "mass2.F"), flow=("mass2.v", "spring.v_b"))
    return s


def two_body_exact(t: np.ndarray, p: dict = TWO) -> np.ndarray:
    """Exact (x1, x2, v1, v2, s) at times ``t``; s' = v1 - v2, m1 v1' = -(k s + d (v1 - v2)) = -m2 v2'."""
    k, d, m1, m2 = p["k"], p["d"], p["m1"], p["m2"]
    a = np.zeros((5, 5))
    a[0, 2] = a[1, 3] = 1.0
    a[4, 2], a[4, 3] = 1.0, -1.0
    a[2, 4], a[2, 2], a[2, 3] = -k / m1, -d / m1, d / m1
    a[3, 4], a[3, 2], a[3, 3] = k / m2, d / m2, -d / m2
    z0 = np.array([p["x1"], p["x2"], p["v1"], p["v2"], p["s0"]])
    return np.array([expm(a * ti) @ z0 for ti in np.atleast_1d(t)])
