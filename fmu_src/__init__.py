"""pythonfmu slave scripts of softroll and the FMI support they import from this package.

``disc_slave``, ``controller_slave`` and ``softlayer_slave`` are thin adapters over the packages ``disc``,
``controller`` and ``softlayer``. The support, one concept per module: ``variables`` (variables and units),
``state_machine`` (``SoftrollSlave``, the FMI 2.0 co-simulation state machine) and ``state_format`` (the
serialised FMU state). It knows no physics and imports nothing from softroll: ``softroll/build.py`` bundles
this package, less the slave scripts, in every FMU under a name unique to that FMU (``<package>_fmi_support``,
the slave's ``from fmu_src import ...`` rewritten to it), as the FMUs share one interpreter in a host.
"""
from .state_format import FmuState
from .state_machine import Refused, SoftrollSlave
from .variables import START_VALUES, UNITS, ParameterError, ParameterGroup, UnitReal, Var

__all__ = ["START_VALUES", "UNITS", "FmuState", "ParameterError", "ParameterGroup", "Refused", "SoftrollSlave",
           "UnitReal", "Var"]
