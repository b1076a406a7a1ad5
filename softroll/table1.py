"""Case 1 statics: Table I and Fig. 5 of the paper, reproduced by the static solver."""
from __future__ import annotations

import time

import numpy as np

from softroll.softlayer import fit_exponent, table1_deformations
from softroll.softlayer.paper_data import TABLE1_DEFORMATION_MM, TABLE1_FORCE_N

from .results import Table1Result, Table1Row
from .scenarios import Table1Config

__all__ = ["format_table1", "run_table1"]


def run_table1(config: Table1Config = Table1Config()) -> Table1Result:
    """Table I with the disc at the centre of the layer. A layer (or radius) under which a Table I load sinks
    the disc beyond the small-strain range raises ``softlayer.validity.ExcessiveIndentationError`` naming the
    load."""
    start = time.perf_counter()
    layer, contact = config.layer, config.contact
    sols = table1_deformations(layer, contact, config.radius, TABLE1_FORCE_N[1:])
    rows = [Table1Row(0.0, 0.0, 0.0, 0.0, 0, 0.0)]
    for force, paper, sol in zip(TABLE1_FORCE_N[1:], TABLE1_DEFORMATION_MM[1:], sols):
        model_mm = sol.max_deformation * 1e3
        rows.append(Table1Row(float(force), float(paper), model_mm, model_mm / paper - 1.0, sol.contact_nodes,
                              sol.contact_width * 1e3))
    rel = np.array([r.rel_err for r in rows[1:]])
    parameters = {"radius_m": config.radius, "width_m": layer.width, "length_m": layer.length,
                  "thickness_m": layer.thickness, "nx": layer.nx, "ny": layer.ny, "E_Pa": layer.youngs_modulus,
                  "nu": layer.poisson_ratio, "density_kg_m3": layer.density, "k_normal_N_per_m3": contact.k_normal}
    return Table1Result(parameters=parameters, rows=rows,
                        exponent=fit_exponent([r.force_N for r in rows], [r.model_mm for r in rows]),
                        max_rel_err=float(np.max(np.abs(rel))), rms_rel_err=float(np.sqrt(np.mean(rel**2))),
                        penetration_mm=float((sols[-1].sinkage - sols[-1].max_deformation) * 1e3),
                        wall_s=time.perf_counter() - start)


def format_table1(result: Table1Result) -> str:
    """Plain-text Table I: force, paper, model, relative error, contact nodes and width."""
    lines = [f"{'force [N]':>10} {'paper [mm]':>11} {'model [mm]':>11} {'rel. err':>9} {'nodes':>6} "
             f"{'width [mm]':>11}"]
    for r in result.rows:
        lines.append(f"{r.force_N:10.2f} {r.paper_mm:11.3f} {r.model_mm:11.4f} {r.rel_err*100:8.2f}% "
                     f"{r.contact_nodes:6d} {r.contact_width_mm:11.2f}")
    lines.append(f"exponent n (F ~ delta^n): {result.exponent:.3f}   max |rel. err|: "
                 f"{result.max_rel_err*100:.2f} %   RMS rel. err: {result.rms_rel_err*100:.2f} %")
    return "\n".join(lines)
