"""Implicit solution of the contact interface on a condensed layer.

Within one implicit step the layer is linear, so its top-surface displacement is
``u_top = u_free + G f`` with the free response ``u_free`` and the compliance ``G`` of the step operator
(see ``CondensedOperator``). Only the candidate nodes near the disc carry contact forces, so Newton's
method runs on their displacements, plus any disc coordinates ``z`` that are unknown too: none for a
layer stepper driven by the disc's motion, the height for statics, the full pose for the monolithic
reference. The disc's own equations come from a callback. G is needed only between the candidates (computed
on demand by the operator); the displacement of the rest of the layer is one banded solve of the forces.

This module is the solver's entry (``solve_surface``, ``solve_interface``); the data are in ``interface_types``,
the numpy solver in ``interface_numpy`` and the compiled kernel's calls in ``kernel``.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from . import kernel
from .interface_numpy import solve_interface_numpy, start_modes
from .interface_types import (NO_DISC_LAW, ConvergenceError, DiscLaw, DiscUnknowns, InterfaceSolution,
                              SurfaceSolution, SurfaceStep)
from .parameters import ContactParameters

__all__ = ["NO_DISC_LAW", "ConvergenceError", "DiscLaw", "DiscUnknowns", "InterfaceSolution", "SurfaceSolution",
           "SurfaceStep", "solve_interface", "solve_surface", "within"]


def within(positions: np.ndarray, centre, distance: float) -> np.ndarray:
    """Mask of the nodes closer than ``distance`` [m] to the disc centre (x, y, ...)."""
    dx, dy = positions[:, 0] - centre[0], positions[:, 1] - centre[1]
    return dx * dx + dy * dy < distance * distance


def solve_surface(contact: ContactParameters, radius: float, operator, step: SurfaceStep, disc: DiscUnknowns, *,
                  u_guess: np.ndarray, near: np.ndarray, tol: float) -> SurfaceSolution:
    """Solve the interface over the whole top surface, on a candidate set that grows as needed.

    ``step`` covers all n_top top nodes, as do the guess ``u_guess`` (n_top, 2) [m] and the initial candidate
    mask ``near``; ``operator`` is the condensed step operator (a ``CondensedOperator``): the compliance between
    the candidates, and one banded solve for the displacement the contact forces cause; radius R [m];
    tol : Newton tolerance [m]. A node outside the candidate set that ends up inside the disc joins it, and
    the solve is redone. Returns a ``SurfaceSolution``.
    """
    near = near.copy()
    passes = 0
    while True:
        passes += 1
        cand = np.flatnonzero(near)
        sol = solve_interface(contact, radius, operator.compliance(cand), step.take(cand), disc,
                              u_guess=u_guess[cand], tol=tol)
        response = operator.response(cand, sol.contact.force)
        u_top = step.u_free + response[operator.top_dofs]
        inside = within(step.X0 + u_top, disc.pose(sol.z), radius) & ~near
        if not inside.any():
            return SurfaceSolution(sol, cand, u_top, response, passes)
        near |= inside


def solve_interface(contact: ContactParameters, radius: float, compliance: np.ndarray, step: SurfaceStep,
                    disc: DiscUnknowns, *, u_guess: Optional[np.ndarray] = None, tol: float = 1e-12,
                    max_iter: int = 40) -> InterfaceSolution:
    """Solve ``u = u_free + G f(u, z)`` and the disc equations for the m nodes of ``step``: the compiled kernel
    where it is built (``kernel.solve_interface``), else ``interface_numpy.solve_interface_numpy``, its
    specification (see there); both give the same solution to round-off."""
    if kernel.compiled is not None:
        u = step.u_free if u_guess is None else u_guess
        modes = start_modes(contact, radius, step, disc, u, disc.z0)
        solution = kernel.solve_interface(contact, radius, compliance, step, disc, modes, u_guess, tol, max_iter)
        if solution is not None:
            return solution
    return solve_interface_numpy(contact, radius, compliance, step, disc, u_guess=u_guess, tol=tol,
                                 max_iter=max_iter)
