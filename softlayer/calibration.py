"""Calibration of the out-of-plane width b against Table I.

The paper gives neither the disc radius R nor the width b. For a thin layer (Winkler scaling) the
force-deformation curve depends only on about b sqrt(R), so for a chosen R this module fits b by least
squares on the ten non-zero rows of Table I: minimise sum_i (delta_model_i(b) - delta_paper_i)^2 [mm^2].
A width at which a Table I load sinks the disc beyond the layer's small-strain range (``softlayer.validity``)
is no candidate: the search steps away from it, and a fit that ends there raises the range error.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .model import LayerModel
from .paper_data import TABLE1_DEFORMATION_MM, TABLE1_FORCE_N
from .parameters import ContactParameters, LayerParameters, check_range
from .statics import solve_static
from .validity import ModelRangeError

__all__ = ["CalibrationResult", "table1_deformations", "calibrate_width", "fit_exponent"]


@dataclass
class CalibrationResult:
    radius: float               # disc radius R [m]
    width: float                # fitted b [m]
    width_sqrt_radius: float    # b sqrt(R) [m^1.5]
    model_mm: np.ndarray        # deformations at the fit [mm], non-zero rows
    rel_err: np.ndarray         # (model - paper) / paper
    rms_rel_err: float
    max_rel_err: float
    evaluations: int


def table1_deformations(layer: LayerParameters, contact: ContactParameters, radius: float,
                        forces=TABLE1_FORCE_N[1:]) -> list:
    """Static solutions with the disc at the centre of the layer for each force [N]."""
    model = LayerModel(layer)
    return [solve_static(model, contact, radius, layer.length / 2, float(w)) for w in forces]


def fit_exponent(force, deformation) -> float:
    """n in F ∝ delta^n by linear least squares in log-log (positive rows only)."""
    force, deformation = np.asarray(force, float), np.asarray(deformation, float)
    keep = (force > 0) & (deformation > 0)
    return float(np.polyfit(np.log(deformation[keep]), np.log(force[keep]), 1)[0])


_OUT_OF_RANGE = 1e30        # cost [mm^2] of a width beyond the model's range


def calibrate_width(radius: float, layer: LayerParameters = LayerParameters(),
                    contact: ContactParameters = ContactParameters(),
                    bounds_b_sqrt_r=(1e-3, 5e-2)) -> CalibrationResult:
    """Fit b [m] for disc radius [m] by least squares on Table I (bounded scalar search on b sqrt(R))."""
    check_range("radius", radius, "m", gt=0)
    paper = TABLE1_DEFORMATION_MM[1:]
    evaluations = 0

    def model_mm(width):
        sols = table1_deformations(replace(layer, width=width), contact, radius)
        return np.array([s.max_deformation for s in sols]) * 1e3

    def cost(b_sqrt_r):
        nonlocal evaluations
        evaluations += 1
        try:
            return float(np.sum((model_mm(b_sqrt_r / np.sqrt(radius)) - paper) ** 2))
        except ModelRangeError:          # too narrow a layer: beyond the model's range, worse than any fit
            return _OUT_OF_RANGE

    from scipy.optimize import minimize_scalar      # here: scipy.optimize costs every CLI start about 0.4 s

    best = minimize_scalar(cost, bounds=bounds_b_sqrt_r, method="bounded", options={"xatol": 1e-7})
    width = best.x / np.sqrt(radius)
    mm = model_mm(width)
    rel = mm / paper - 1.0
    return CalibrationResult(radius, float(width), float(best.x), mm, rel, float(np.sqrt(np.mean(rel**2))),
                             float(np.max(np.abs(rel))), evaluations)
