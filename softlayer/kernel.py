"""The compiled kernel: which implementation of the layer step runs, and the kernel's calls by name.

``softlayer/_kernel.c`` (built by ``pip install`` as ``softlayer._kernel``, optional) takes a layer step in one
call (``advance``, from ``LayerIntegrator._advance_compiled``), and the interface solve, the frozen-mode Newton
solve, the contact law and the banded solves of the rest; the numpy code (``LayerIntegrator._advance_numpy``,
``interface_numpy``, ``contact.evaluate_contact``) is the specification the kernel is tested against. Both give
the same results to round-off.

Each entry takes one dict of its numbers and arrays by the names of the C fields they fill (the X-macro lists
in ``_kernel.c``); the kernel checks every array's kind, size and writability, and refuses a name missing or
unknown, so two arrays of one size cannot trade places unseen.

The compiled kernel runs when it is built from the ``_kernel.c`` beside it (its SHA-256, compiled in, is checked
at import); ``SOFTLAYER_KERNEL=numpy`` in the environment (read at import) selects numpy anyway (``compiled`` or
unset: the default; any other value is warned about). ``NAME`` says which runs, ``REASON`` why numpy runs where
it does.
"""
from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path
from typing import Optional

import numpy as np

from .contact import ContactModes, ContactResult, ContactState
from .interface_types import (NO_DISC_LAW, ConvergenceError, DiscUnknowns, InterfaceSolution, NewtonMatrix,
                              NewtonSolve, SurfaceStep, filled)

__all__ = ["NAME", "REASON", "KernelContact", "compiled", "evaluate", "newton", "solve_interface"]

def _import_failure(exc: ImportError, folder: Path = Path(__file__).parent) -> str:
    """Why ``softlayer._kernel`` does not import from ``folder``, for the fallback's warning: no build at all,
    builds for another interpreter only (named by their file names), or the loader's own error."""
    import importlib.machinery
    import sys

    builds = sorted(p.name for p in folder.glob("_kernel*") if p.suffix in (".so", ".pyd"))
    loadable = [name for name in builds if any(name == "_kernel" + suffix
                                               for suffix in importlib.machinery.EXTENSION_SUFFIXES)]
    this = "CPython %d.%d" % sys.version_info[:2]
    if not builds:
        return "softlayer._kernel is not built (no C compiler at install time?); reinstall with one (pip install .)"
    if not loadable:
        return (f"softlayer._kernel is built only for another Python ({', '.join(builds)}), not for {this}; "
                "reinstall softroll for this interpreter")
    return f"softlayer._kernel ({', '.join(loadable)}) does not load in {this}: {exc}"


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
        REASON = _import_failure(exc)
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


#: softlayer._kernel.interface's statuses besides 0 (converged) and 1 (not converged); newton's singular status
SINGULAR, TOO_MANY_ROUNDS = 2, 3


def solve_interface(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, modes: ContactModes,
                    u_guess, tol, max_iter) -> Optional[InterfaceSolution]:
    """``interface_numpy.solve_interface_numpy`` in one call of ``softlayer._kernel.interface`` from the first
    round's ``modes``; None where the kernel stops at its limit of 3 m + 8 rounds (the numpy solver then takes
    over). Raises ConvergenceError as the numpy solver does."""
    m = len(step.X0)
    u = np.array(step.u_free if u_guess is None else u_guess, float)          # the kernel updates u, z in place
    z = np.array(disc.z0, float)
    out = KernelContact(m)
    status, iterations, rounds = compiled.interface(_problem(contact, radius, compliance, step, disc, modes, u, z,
                                                             out, tol, max_iter))
    if status == TOO_MANY_ROUNDS:
        return None
    result = out.result(contact.mu_kinetic)
    if status == SINGULAR:
        raise ConvergenceError(f"singular interface Jacobian in active-set round {rounds} "
                               f"({int(result.state.active.sum())} of {m} candidate nodes in contact)")
    if status != 0:
        raise ConvergenceError(f"contact interface did not converge ({iterations} Newton iterations in {rounds} "
                               f"active-set rounds, {m} candidate nodes, {int(result.state.active.sum())} in contact)")
    return InterfaceSolution(u, z, result, iterations, rounds)


def newton(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, u, z, modes: ContactModes, tol,
           max_iter) -> NewtonSolve:
    """``interface_numpy.newton_numpy`` in one call of ``softlayer._kernel.newton``, with its last Newton
    matrix."""
    m, k = len(step.X0), len(disc.z0)
    n = 2 * int(np.count_nonzero(modes.touching)) + k
    u, z = np.array(u, float), np.array(z, float)            # the kernel updates them in place
    out = KernelContact(m)
    lu, piv = np.empty((n, n), order="F"), np.empty(n, np.intc)
    z_rows, z_cols = np.empty((k, n)), np.empty((n, k))
    arguments = _problem(contact, radius, compliance, step, disc, modes, u, z, out, tol, max_iter)
    arguments.update(lu=lu.reshape(-1, order="F"), piv=piv, z_rows=z_rows, z_cols=z_cols)
    status, iterations, have_linear = compiled.newton(arguments)
    result = out.result(contact.mu_kinetic, derivatives=status != 0, disc=True)
    if status == SINGULAR:
        raise ConvergenceError(f"singular interface Jacobian at Newton iteration {iterations} "
                               f"({int(result.state.active.sum())} of {m} candidate nodes in contact)")
    linear = NewtonMatrix(lu, piv, n - k, z_rows, z_cols) if have_linear else None
    return NewtonSolve(u, z, result, status == 0, iterations, linear, out.changed)


def evaluate(contact, radius, step: SurfaceStep, disc: DiscUnknowns, u, z, modes: ContactModes,
             derivatives: bool) -> ContactResult:
    """``interface_numpy.evaluate_numpy`` in one call of ``softlayer._kernel.evaluate``."""
    out = KernelContact(len(step.X0))
    compiled.evaluate(dict(
        _law_numbers(contact, radius, step, disc), **_law_arrays(step, disc, modes), **out.arguments(),
        u=np.ascontiguousarray(u, float), z=np.asarray(z, float)))
    return out.result(contact.mu_kinetic, derivatives=derivatives, disc=derivatives and len(disc.z0) > 0)


def _law_numbers(contact, radius, step: SurfaceStep, disc: DiscUnknowns) -> dict:
    """The contact law's numbers: sizes, gains [N/m^3, N s/m^3], friction coefficients, R [m], the velocity
    gain [1/s]."""
    return dict(m=len(step.X0), k=len(disc.z0), k_n=contact.k_normal, r_n=contact.r_normal,
                k_t=contact.k_tangential, r_t=contact.r_tangential, mu_s=contact.mu_static,
                mu_k=contact.mu_kinetic, radius=radius, gain=step.velocity_gain)


def _law_arrays(step: SurfaceStep, disc: DiscUnknowns, modes: ContactModes) -> dict:
    """The contact law's step data and the frozen modes, by the kernel's names."""
    state = step.state
    return dict(X0=step.X0, X_prev=step.X_prev, v_offset=step.velocity_offset, area=step.area,
                elongation0=state.elongation, pose_prev=step.pose_prev, active0=state.active,
                sliding0=state.sliding, pose0=disc.pose0, twist0=disc.twist0, P=disc.P, T=disc.T,
                touching=modes.touching, sticking=modes.sticking, slip_sign=modes.slip_sign, slip_mu=modes.slip_mu)


def _problem(contact, radius, compliance, step: SurfaceStep, disc: DiscUnknowns, modes: ContactModes, u, z,
             out: "KernelContact", tol, max_iter) -> dict:
    """The arguments that ``softlayer._kernel.newton`` and ``.interface`` both take: the step, the disc, the
    compliance, the modes (frozen, or the first round's), the iterate u, z (updated in place) and ``out``, where
    the interface comes back. ``newton`` takes its Newton matrix besides."""
    law = disc.law if len(disc.z0) else NO_DISC_LAW
    return dict(_law_numbers(contact, radius, step, disc), max_iter=max_iter, tol=tol,
                **_law_arrays(step, disc, modes), u_free=step.u_free, A=law.A, b=law.b, B=law.B, G=compliance,
                u=u, z=z, **out.arguments(), changed=out.changed)


class KernelContact:
    """The arrays in which ``softlayer._kernel`` returns the interface of m nodes (``arguments``: by the kernel's
    names), and the ContactResult over their first ``count`` nodes (``result``). Without ``derivatives``
    (``advance``, which returns none) the derivatives and the changed-mode flags are None."""

    def __init__(self, m: int, derivatives: bool = True):
        self.force = np.empty(2 * m)
        (self.normal, self.tangential, self.penetration, self.rate, self.slip_velocity, self.elongation,
         self.nat_sign) = np.empty((7, m))
        self.wrench, self.spring_energy = np.empty(3), np.empty(1)               # [N, N, N m], [J]
        # active, sliding, the laws' touching and sticking, within the friction bound (, modes changed)
        flags = np.empty((6 if derivatives else 5, m), bool)
        self.active, self.sliding, self.nat_touching, self.nat_sticking, self.within = flags[:5]
        self.changed = flags[5] if derivatives else None
        self.dfdX, self.dfdV, self.d_theta, self.d_omega, self.arm = (
            (np.empty(size * m) for size in (4, 4, 2, 2, 2)) if derivatives else (None,) * 5)

    def arguments(self) -> dict:
        """The output arrays by the kernel's names (CONTACT_ARRAYS, and DERIVATIVE_ARRAYS where kept)."""
        named = dict(force=self.force, normal=self.normal, tangential=self.tangential, penetration=self.penetration,
                     rate=self.rate, slip_velocity=self.slip_velocity, active=self.active, sliding=self.sliding,
                     elongation=self.elongation, wrench=self.wrench, spring_energy=self.spring_energy,
                     nat_touching=self.nat_touching, nat_sticking=self.nat_sticking, nat_sign=self.nat_sign,
                     within_bound=self.within)
        if self.dfdX is not None:
            named.update(dfdX=self.dfdX, dfdV=self.dfdV, d_theta=self.d_theta, d_omega=self.d_omega, arm=self.arm)
        return named

    def result(self, mu_kinetic: float, count: Optional[int] = None, derivatives: bool = False,
               disc: bool = False) -> ContactResult:
        """The ContactResult of the first ``count`` nodes (default all), with the derivatives with respect to the
        nodes where ``derivatives``, and to the disc as well where ``disc``."""
        c = len(self.normal) if count is None else count
        extra = {}
        if derivatives:
            extra = dict(dfdX=self.dfdX[:4 * c].reshape(c, 2, 2), dfdV=self.dfdV[:4 * c].reshape(c, 2, 2))
            if disc:
                extra.update(d_theta=self.d_theta[:2 * c].reshape(c, 2), d_omega=self.d_omega[:2 * c].reshape(c, 2),
                             arm=self.arm[:2 * c].reshape(c, 2))
        return ContactResult(force=self.force[:2 * c].reshape(c, 2), normal=self.normal[:c],
                             tangential=self.tangential[:c], penetration=self.penetration[:c],
                             normal_rate=self.rate[:c], slip_velocity=self.slip_velocity[:c],
                             state=ContactState(self.active[:c], self.sliding[:c], self.elongation[:c]),
                             wrench=self.wrench, spring_energy=float(self.spring_energy[0]),
                             natural=ContactModes(self.nat_touching[:c], self.nat_sticking[:c], self.nat_sign[:c],
                                                  filled(c, mu_kinetic)),
                             within_bound=self.within[:c], **extra)
