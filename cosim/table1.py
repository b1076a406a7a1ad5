"""Case 1 statics: Table I and Fig. 5 of the paper, reproduced by the static solver."""
from __future__ import annotations

import numpy as np

from softlayer import ContactParameters, LayerParameters, fit_exponent, table1_deformations
from softlayer.paper_data import TABLE1_DEFORMATION_MM, TABLE1_FORCE_N

__all__ = ["run_table1", "format_table1"]


def run_table1(layer: LayerParameters = LayerParameters(), contact: ContactParameters = ContactParameters(),
               radius: float = 0.05) -> dict:
    """Table I with the disc at the centre of the layer; keys are stable (other tools read them)."""
    sols = table1_deformations(layer, contact, radius, TABLE1_FORCE_N[1:])
    rows = [{"force_N": 0.0, "paper_mm": 0.0, "model_mm": 0.0, "rel_err": 0.0, "contact_nodes": 0,
             "contact_width_mm": 0.0}]
    for force, paper, sol in zip(TABLE1_FORCE_N[1:], TABLE1_DEFORMATION_MM[1:], sols):
        model_mm = sol.max_deformation * 1e3
        rows.append({"force_N": float(force), "paper_mm": float(paper), "model_mm": model_mm,
                     "rel_err": model_mm / paper - 1.0, "contact_nodes": sol.contact_nodes,
                     "contact_width_mm": sol.contact_width * 1e3})
    rel = np.array([r["rel_err"] for r in rows[1:]])
    return {
        "parameters": {"radius_m": radius, "width_m": layer.width, "length_m": layer.length,
                       "thickness_m": layer.thickness, "nx": layer.nx, "ny": layer.ny,
                       "E_Pa": layer.youngs_modulus, "nu": layer.poisson_ratio,
                       "density_kg_m3": layer.density, "k_normal_N_per_m": contact.k_normal},
        "rows": rows,
        "exponent": fit_exponent([r["force_N"] for r in rows], [r["model_mm"] for r in rows]),
        "max_rel_err": float(np.max(np.abs(rel))),
        "rms_rel_err": float(np.sqrt(np.mean(rel**2))),
        "penetration_mm": float((sols[-1].sinkage - sols[-1].max_deformation) * 1e3),
    }


def format_table1(result: dict) -> str:
    """Plain-text Table I: force, paper, model, relative error, contact nodes and width."""
    lines = [f"{'force [N]':>10} {'paper [mm]':>11} {'model [mm]':>11} {'rel. err':>9} {'nodes':>6} "
             f"{'width [mm]':>11}"]
    for r in result["rows"]:
        lines.append(f"{r['force_N']:10.2f} {r['paper_mm']:11.3f} {r['model_mm']:11.4f} {r['rel_err']*100:8.2f}% "
                     f"{r['contact_nodes']:6d} {r['contact_width_mm']:11.2f}")
    lines.append(f"exponent n (F ~ delta^n): {result['exponent']:.3f}   max |rel. err|: "
                 f"{result['max_rel_err']*100:.2f} %   RMS rel. err: {result['rms_rel_err']*100:.2f} %")
    return "\n".join(lines)
