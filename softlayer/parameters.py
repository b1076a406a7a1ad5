"""Parameters of the soft layer and of its penalty contact interface.

Every default carries its unit and its source: the paper (Narwal & Gupta) where it gives a value,
and a stated choice where it is silent. Each field's metadata holds ``unit`` and ``description`` so
that the FMU adapters can publish the same parameters with the same units.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["DEFAULT_NODE_AREA_M2", "LayerParameters", "ContactParameters", "check_range"]

# Out-of-plane width b fitted to Table I for R = 0.05 m by `softroll calibrate --radius 0.05`
# (least squares on the ten non-zero rows, default mesh and penalty, see softlayer/calibration.py).
# Only b*sqrt(R) matters for a thin layer (Winkler scaling), so another radius needs another b.
DEFAULT_WIDTH_M = 0.03552


def _param(default, unit: str, description: str, source: str):
    return field(default=default, metadata={"unit": unit, "description": description, "source": source})


def check_range(name: str, value: float, unit: str = "", *, gt: float | None = None, ge: float | None = None,
                lt: float | None = None, le: float | None = None) -> None:
    """Raise ``ValueError`` naming ``name`` and its allowed range unless ``value`` lies in it."""
    ok = (isinstance(value, (int, float)) and math.isfinite(value) and (gt is None or value > gt)
          and (ge is None or value >= ge) and (lt is None or value < lt) and (le is None or value <= le))
    if not ok:
        bounds = [f"{op} {bound:g}" for op, bound in ((">", gt), (">=", ge), ("<", lt), ("<=", le))
                  if bound is not None]
        rng = " and ".join(bounds) if bounds else "finite"
        raise ValueError(f"{name} must be {rng}{' ' + unit if unit else ''}, got {value!r}")


@dataclass(frozen=True)
class LayerParameters:
    """The silicone-rubber layer: geometry, mesh, material and damping (the C-, I- and R-fields)."""

    length: float = _param(0.25, "m", "layer length along x", "paper, Sec. III")
    thickness: float = _param(0.005, "m", "layer thickness along y", "paper, Sec. III")
    width: float = _param(DEFAULT_WIDTH_M, "m", "out-of-plane thickness b of the plane-stress layer",
                          "fit to Table I for R = 0.05 m (softroll calibrate)")
    nx: int = _param(200, "1", "elements along the length", "choice: 1.25 mm elements")
    ny: int = _param(3, "1", "element layers through the thickness", "paper, Fig. 4: three layers")
    youngs_modulus: float = _param(1.7e6, "Pa", "Young's modulus E", "paper, Sec. III")
    poisson_ratio: float = _param(0.48, "1", "Poisson's ratio nu", "paper, Sec. III")
    density: float = _param(1100.0, "kg/m3", "mass density rho", "choice: typical silicone rubber")
    rayleigh_alpha: float = _param(0.0, "1/s", "mass-proportional damping alpha in C = alpha M + beta K",
                                   "choice: paper says only 'constant'")
    rayleigh_beta: float = _param(1e-3, "s", "stiffness-proportional damping beta in C = alpha M + beta K",
                                  "choice: paper says only 'constant'")
    lumped_mass: bool = _param(False, "1", "use the row-sum lumped mass matrix instead of the consistent one",
                               "choice")

    def __post_init__(self) -> None:
        check_range("length", self.length, "m", gt=0)
        check_range("thickness", self.thickness, "m", gt=0)
        check_range("width", self.width, "m", gt=0)
        for name in ("nx", "ny"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        check_range("youngs_modulus", self.youngs_modulus, "Pa", gt=0)
        check_range("poisson_ratio", self.poisson_ratio, "", gt=-1, lt=0.5)
        check_range("density", self.density, "kg/m3", gt=0)
        check_range("rayleigh_alpha", self.rayleigh_alpha, "1/s", ge=0)
        check_range("rayleigh_beta", self.rayleigh_beta, "s", ge=0)


#: Tributary area [m^2] of an interior top node of the default mesh: a 1.25 mm element (0.25 m / 200) times
#: the default width b = 35.52 mm, 4.44e-5 m^2. The penalty defaults per unit area are the former per-node
#: values (2e6 N/m, 1 N s/m) over this area, to 11 digits, so that nx = 200 keeps its results.
DEFAULT_NODE_AREA_M2 = 0.25 / 200 * DEFAULT_WIDTH_M


@dataclass(frozen=True)
class ContactParameters:
    """The penalty interface of Fig. 3: a normal spring K28 and damper R29 (compression only) and a tangential
    spring K23 and damper R24 limited by Coulomb friction, given per unit contact area.

    Each top node carries them over its tributary area: its share of the surface length,
    (x_{i+1} - x_{i-1}) / 2 (half an element at the ends), times the width b (``LayerModel.top_area``). The
    total interface stiffness of a contact patch is then independent of the mesh, so the penetration and the
    contact-entry behaviour converge as the mesh is refined. (The gains used to be per contact node, 2e6 N/m
    and 1 N s/m: the defaults here times an interior node's area at nx = 200, DEFAULT_NODE_AREA_M2. A
    per-node stiffness made the interface stiffen with the mesh.)
    """

    k_normal: float = _param(4.5045045045e10, "N/m3", "normal penalty stiffness K28 per unit contact area",
                             "choice: 2e6 N/m per 1.25 mm x 35.52 mm node; penetration < 5 % of the layer "
                             "deformation at 98.1 N")
    r_normal: float = _param(2.25225225225e4, "N.s/m3", "normal penalty damping R29 per unit contact area",
                             "choice: 1 N s/m per 1.25 mm x 35.52 mm node; damps the node-on-spring mode "
                             "without a large entry jump")
    k_tangential: float = _param(4.5045045045e10, "N/m3", "tangential penalty stiffness K23 per unit contact area",
                                 "choice: equal to K28")
    r_tangential: float = _param(2.25225225225e4, "N.s/m3", "tangential penalty damping R24 per unit contact area",
                                 "choice: equal to R29")
    mu_static: float = _param(0.8, "1", "static friction coefficient mu_s", "choice: rubber on steel")
    mu_kinetic: float = _param(0.6, "1", "kinetic friction coefficient mu_k", "choice: rubber on steel")

    def __post_init__(self) -> None:
        check_range("k_normal", self.k_normal, "N/m3", gt=0)
        check_range("r_normal", self.r_normal, "N.s/m3", ge=0)
        check_range("k_tangential", self.k_tangential, "N/m3", gt=0)
        check_range("r_tangential", self.r_tangential, "N.s/m3", ge=0)
        check_range("mu_static", self.mu_static, "", ge=0)
        check_range("mu_kinetic", self.mu_kinetic, "", ge=0, le=self.mu_static)
