"""A generic FMI 2.0 co-simulation master: FMU choke point, systems (Python, SSP, OSP-IS: readers and
writers), master algorithms and ``simulate``. It knows no physics and imports nothing of softroll's
application, so it can co-simulate any FMUs."""
from .algorithms import (
    ALGORITHMS,
    EnergyConfig,
    GaussSeidelConfig,
    InterfaceJacobianConfig,
    IterativeConfig,
    JacobiConfig,
    RejectedStep,
)
from .fmu import FmuCallError, FmuInstance
from .master import (AlgorithmConfig, BondReport, CosimResult, DivergenceError, Experiment, Observer, Run,
                     algorithm_config, simulate)
from .osp import GroupConnection, VariableGroup, port, read_osp, read_osp_model_description, write_osp, write_osp_model_description
from .ssp import read_ssp, read_ssv, write_ssp, write_ssv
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
    "DivergenceError",
    "EnergyConfig",
    "Experiment",
    "InterfaceJacobianConfig",
    "FmuCallError",
    "FmuInstance",
    "GroupConnection",
    "GaussSeidelConfig",
    "IterativeConfig",
    "JacobiConfig",
    "Observer",
    "PowerBond",
    "RejectedStep",
    "Run",
    "System",
    "SystemDefinitionError",
    "UnitMismatchError",
    "VariableGroup",
    "VariableRef",
    "algorithm_config",
    "port",
    "read_osp",
    "read_osp_model_description",
    "read_ssp",
    "read_ssv",
    "simulate",
    "write_osp",
    "write_osp_model_description",
    "write_ssp",
    "write_ssv",
]
