"""pythonfmu slave scripts of softroll and their FMI support helpers.

``disc_slave``, ``controller_slave`` and ``softlayer_slave`` are thin adapters over the packages
``disc``, ``controller`` and ``softlayer``; ``build_fmu.py`` stages each one with its own renamed copy
of ``fmi_support`` and builds ``Disc.fmu``, ``Controller.fmu`` and ``SoftLayer.fmu``.
"""
from .fmi_support import UNITS, ParameterError, ParameterGroup, SoftrollSlave, UnitReal, Var

__all__ = ["UNITS", "ParameterError", "ParameterGroup", "SoftrollSlave", "UnitReal", "Var"]
