"""SoftLayer.fmu (instance "layer"): the FE layer and penalty contact of ``softlayer/`` as a slave.

Ports (softroll convention): the disc pose quasi-port ``contact.x``, ``contact.y`` [m], ``contact.theta``
[rad] and the flows ``contact.v_x``, ``contact.v_y`` [m/s], ``contact.omega`` [rad/s] in; the efforts
``contact.F_x``, ``contact.F_y`` [N], ``contact.tau`` [N.m] out (the wrench of the layer on the disc about
its centre, at the end of the step). Observables: ``contact_node_count``, ``contact_width``,
``max_deformation``, ``elastic_energy``, ``dissipated_energy`` and the top-surface arrays
``surface.uy[i]``, ``surface.Fn[i]``, ``surface.Ft[i]`` (i = 1..n_top, 1-based).

Parameters: ``layer.*`` (LayerParameters), ``interface.*`` (ContactParameters), ``disc_radius`` and
``initial.equilibrium`` / ``initial.x`` / ``initial.weight``: when ``initial.equilibrium`` is true the
layer starts in the static equilibrium of a disc at initial.x under initial.weight
(``LayerStepper.set_equilibrium``), otherwise undeformed and at rest.

``layer.nx`` is structural: n_top, hence the length of the surface arrays, is fixed when the FMU is built
from the start value of ``layer.nx``. The parameter stays visible (variability fixed), but a value
other than the build-time default is refused at initialisation; rebuild the FMU to change it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import softlayer
from fmu_src.fmi_support import ParameterError, SoftrollSlave, Var
from softlayer.dynamics import LayerStepper
from softlayer.mesh import QuadMesh
from softlayer.parameters import ContactParameters, LayerParameters


@dataclass(frozen=True)
class DiscGeometry:
    """The disc as the layer sees it: its radius [m], > 0."""

    disc_radius: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.disc_radius) and self.disc_radius > 0.0):
            raise ValueError(f"disc_radius must be > 0 m, got {self.disc_radius!r}")


@dataclass(frozen=True)
class InitialEquilibrium:
    """Initial layer state: static equilibrium of a disc at x [m] under weight [N] >= 0, if enabled."""

    equilibrium: bool
    x: float
    weight: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.weight) and self.weight >= 0.0):
            raise ValueError(f"weight must be >= 0 N, got {self.weight!r}")


@dataclass(frozen=True)
class SolverSettings:
    """The layer's integrator: largest internal BDF2 step max_step [s], > 0 (a communication step is split
    into equal steps no longer than this)."""

    max_step: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_step) and self.max_step > 0.0):
            raise ValueError(f"max_step must be > 0 s, got {self.max_step!r}")


SOLVER_META = {"max_step": ("s", "largest internal BDF2 step of the layer; a communication step is split into "
                                 "equal steps no longer than this (1.25 ms: converged, see the README)")}
LAYER_META = {"nx": ("1", "elements along the length; structural: fixed when the FMU is built, it sets the "
                         "length of the surface.* arrays")}
GEOMETRY_META = {"disc_radius": ("m", "radius of the disc in contact with the layer")}
INITIAL_META = {
    "equilibrium": ("1", "start in static equilibrium with the disc (else undeformed and at rest)"),
    "x": ("m", "x of the disc centre for the initial equilibrium"),
    "weight": ("N", "disc weight for the initial equilibrium"),
}
INPUTS = (
    Var("contact.x", "m", "x of the disc centre (pose in)"),
    Var("contact.y", "m", "y of the disc centre (pose in)"),
    Var("contact.theta", "rad", "rotation angle of the disc, counter-clockwise (pose in)"),
    Var("contact.v_x", "m/s", "velocity of the disc centre along x (flow in)"),
    Var("contact.v_y", "m/s", "velocity of the disc centre along y (flow in)"),
    Var("contact.omega", "rad/s", "angular velocity of the disc, counter-clockwise (flow in)"),
)
WRENCH = (
    Var("contact.F_x", "N", "contact force on the disc along x (effort out)"),
    Var("contact.F_y", "N", "contact force on the disc along y (effort out)"),
    Var("contact.tau", "N.m", "contact moment on the disc about its centre, counter-clockwise (effort out)"),
)
COUNT = (Var("contact_node_count", "1", "number of top-surface nodes in contact"),)
OBSERVABLES = (
    Var("contact_width", "m", "span between the outermost contact nodes"),
    Var("max_deformation", "m", "largest downward displacement of the top surface"),
    Var("elastic_energy", "J", "strain energy of the layer"),
    Var("dissipated_energy", "J", "energy dissipated since the start (layer damping, dampers, friction)"),
)


def surface_nodes(layer: LayerParameters) -> np.ndarray:
    """Undeformed x [m] of the top-surface nodes of ``layer`` (fixes n_top when the FMU is built)."""
    mesh = QuadMesh(layer.length, layer.thickness, layer.nx, layer.ny)
    return mesh.nodes[mesh.top_nodes, 0]


def _surface(symbol: str, unit: str, text: str, xs: tuple[float, ...]) -> tuple[Var, ...]:
    return tuple(Var(f"surface.{symbol}[{i}]", unit, f"{text} of top-surface node {i} at undeformed x = {x:.6g} m")
                 for i, x in enumerate(xs, start=1))


class SoftLayer(SoftrollSlave):
    """Thin FE layer with a penalty contact interface under a rigid disc."""

    description = ("Soft silicone-rubber layer (Q4 FE, Rayleigh damping) with penalty contact and Coulomb friction "
                   "under a rigid disc (Narwal & Gupta)")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.check_bundled(softlayer)
        self.layer_group = self.add_parameters(LayerParameters, prefix="layer.", meta=LAYER_META)
        self.interface_group = self.add_parameters(ContactParameters, prefix="interface.")
        self.geometry_group = self.add_parameters(DiscGeometry, meta=GEOMETRY_META)
        self.initial_group = self.add_parameters(InitialEquilibrium, prefix="initial.", meta=INITIAL_META)
        self.solver_group = self.add_parameters(SolverSettings, prefix="solver.", meta=SOLVER_META)
        self.motion = self.add_inputs(INPUTS)
        self.built_layer = self.layer_group.build()
        xs = surface_nodes(self.built_layer)
        self.wrench = self.add_outputs(WRENCH)
        self.count = self.add_outputs(COUNT, integer=True)
        self.observables = self.add_outputs(OBSERVABLES)
        self.uy = self.add_outputs(_surface("uy", "m", "vertical displacement", xs))
        self.fn = self.add_outputs(_surface("Fn", "N", "normal contact force", xs))
        self.ft = self.add_outputs(_surface("Ft", "N", "tangential contact force", xs))
        self.stepper: LayerStepper | None = None

    def initialize(self) -> None:
        layer = self.layer_group.build()
        n_top, built_nx = len(self.uy), self.built_layer.nx
        if layer.nx != built_nx:
            raise ParameterError(f"layer.nx is structural: this FMU was built with layer.nx = {built_nx} "
                                 f"(surface arrays of {n_top} nodes), got {layer.nx}; rebuild the FMU to change it")
        init = self.initial_group.build()
        if init.equilibrium and not 0.0 <= init.x <= layer.length:
            raise ParameterError(f"initial.x must be within [0, {layer.length:g}] m (layer.length), got {init.x!r}")
        self.stepper = self._make_stepper()
        if self.stepper.n_top != n_top:
            raise RuntimeError(f"LayerStepper has {self.stepper.n_top} top nodes, the FMU was built for {n_top}")
        if init.equilibrium:
            self.stepper.set_equilibrium(init.x, init.weight)
        else:
            self.stepper.reset()
        self._publish()

    def _make_stepper(self) -> LayerStepper:
        return LayerStepper(self.layer_group.build(), self.interface_group.build(),
                            self.geometry_group.build().disc_radius, self.solver_group.build().max_step)

    def advance(self, t: float, dt: float) -> None:
        self.stepper.step(dt, self.motion[:3].copy(), self.motion[3:].copy())
        self._publish()

    def _publish(self) -> None:
        s = self.stepper
        self.wrench[:] = s.wrench
        self.count[0] = s.contact_node_count
        self.observables[:] = (s.contact_width, s.max_deformation, s.elastic_energy, s.dissipated_energy)
        self.uy[:] = s.top_displacement_y
        self.fn[:] = s.top_normal_force
        self.ft[:] = s.top_tangential_force

    def get_model_state(self) -> dict | None:
        return None if self.stepper is None else self.stepper.get_state()

    def set_model_state(self, state: dict | None) -> None:
        if state is None:
            self.stepper = None
            return
        if self.stepper is None:        # restored into an instance not yet initialised
            self.stepper = self._make_stepper()
        self.stepper.set_state(state)
