"""softroll co-simulation: FMU choke point, systems (Python / SSP / OSP), master algorithms."""
from .algorithms import (
    ALGORITHMS,
    EnergyConfig,
    GaussSeidelConfig,
    IterativeConfig,
    JacobiConfig,
    RejectedStep,
)
from .fmu import FmuCallError, FmuInstance
from .master import AlgorithmConfig, BondReport, CosimResult, Experiment, algorithm_config, simulate
from .osp import read_osp
from .ssp import read_ssp
from .system import (
    CausalityError,
    Component,
    Connection,
    DefaultExperiment,
    PowerBond,
    System,
    SystemDefinitionError,
    UnitMismatchError,
    VariableRef,
)

__all__ = [
    "ALGORITHMS",
    "AlgorithmConfig",
    "BondReport",
    "CausalityError",
    "Component",
    "Connection",
    "CosimResult",
    "DefaultExperiment",
    "EnergyConfig",
    "Experiment",
    "FmuCallError",
    "FmuInstance",
    "GaussSeidelConfig",
    "IterativeConfig",
    "JacobiConfig",
    "PowerBond",
    "RejectedStep",
    "System",
    "SystemDefinitionError",
    "UnitMismatchError",
    "VariableRef",
    "algorithm_config",
    "read_osp",
    "read_ssp",
    "simulate",
]
