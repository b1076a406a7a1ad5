"""Minimal FMI unit support for the test FMUs: a Real with a ``unit`` and UnitDefinitions in the XML.

Kept local to the tests so that the test FMUs depend on nothing but pythonfmu.
"""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Slave, Real

# SI base-unit exponents of the units the test FMUs use.
BASE_UNITS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "m/s": {"m": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "J": {"kg": 1, "m": 2, "s": -2},
}


class UnitReal(Real):
    """pythonfmu Real that writes a ``unit`` attribute."""

    def __init__(self, name: str, unit: str | None = None, **kwargs):
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self) -> Element:
        node = super().to_xml()
        if self.unit is not None:
            node.find("Real").set("unit", self.unit)
        return node


class UnitSlave(Fmi2Slave):
    """Fmi2Slave that writes <UnitDefinitions> for the units of its UnitReal variables."""

    def to_xml(self, model_options: dict[str, str] = dict()) -> Element:
        root = super().to_xml(model_options)
        units = sorted({v.unit for v in self.vars.values() if getattr(v, "unit", None)})
        if units:
            defs = Element("UnitDefinitions")
            for name in units:
                unit = SubElement(defs, "Unit", {"name": name})
                SubElement(unit, "BaseUnit", {k: str(e) for k, e in BASE_UNITS[name].items()})
            index = [child.tag for child in root].index("CoSimulation") + 1
            root.insert(index, defs)
        return root
