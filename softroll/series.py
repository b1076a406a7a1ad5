"""The one definition of the time-series columns that every Case 1 and Case 2 run records.

Each column has its unit, a description and the FMU output it comes from in a co-simulation (``None``
where no FMU output carries it). The monolithic reference records the same columns, the CSV writes them
with their units, and the co-simulation maps FMU outputs onto them. Adding a column means one entry here,
its value in :meth:`softroll.monolithic.MonolithicReference.record` and, if an FMU outputs it, its variable.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["COLUMNS", "Column", "RECORDED", "UNITS", "fmu_variables"]


@dataclass(frozen=True)
class Column:
    """One time-series column: ``name``, SI ``unit``, ``description``, and the ``fmu`` output
    (``instance.variable``) it is read from in a co-simulation, if any."""

    name: str
    unit: str
    description: str
    fmu: str | None = None


COLUMNS = (
    Column("t", "s", "time"),
    Column("x", "m", "x of the disc centre", "disc.contact.x"),
    Column("y", "m", "y of the disc centre", "disc.contact.y"),
    Column("theta", "rad", "rotation angle of the disc, counter-clockwise", "disc.contact.theta"),
    Column("vx", "m/s", "velocity of the disc centre along x", "disc.contact.v_x"),
    Column("vy", "m/s", "velocity of the disc centre along y", "disc.contact.v_y"),
    Column("omega", "rad/s", "angular velocity of the disc, counter-clockwise", "disc.contact.omega"),
    Column("p_x", "kg.m/s", "linear momentum of the disc along x", "disc.p_x"),
    Column("p_y", "kg.m/s", "linear momentum of the disc along y", "disc.p_y"),
    Column("L_z", "kg.m2/s", "angular momentum of the disc about its centre", "disc.L_z"),
    Column("F_c", "N", "actuator force of the PD controller", "controller.actuator.F"),
    Column("x_d", "m", "desired position of the trajectory", "controller.x_d"),
    Column("contact_nodes", "1", "top-surface nodes in contact", "softlayer.contact_node_count"),
    Column("contact_width", "m", "span between the outermost contact nodes", "softlayer.contact_width"),
    Column("max_deformation", "m", "largest downward displacement of the top surface", "softlayer.max_deformation"),
    Column("F_x", "N", "contact force on the disc along x", "softlayer.contact.F_x"),
    Column("F_y", "N", "contact force on the disc along y", "softlayer.contact.F_y"),
    Column("tau", "N.m", "contact moment on the disc about its centre", "softlayer.contact.tau"),
    Column("dissipated", "J", "energy dissipated in the layer since the start (material damping, contact "
           "dampers, friction)", "softlayer.dissipated_energy"),
    Column("sinkage", "m", "descent of the disc centre from first touch on the undeformed layer, (H + R) - y"),
)
#: the columns a run records at every step (``sinkage`` is derived from ``y``)
RECORDED = tuple(c.name for c in COLUMNS if c.name != "sinkage")
UNITS = {c.name: c.unit for c in COLUMNS}


def fmu_variables() -> dict[str, str]:
    """Column name -> the FMU output it is read from in a co-simulation."""
    return {c.name: c.fmu for c in COLUMNS if c.fmu is not None}
