"""Master algorithms: configs (dataclasses), algorithm classes and the name registry."""
from .base import Algorithm, FixedStepAlgorithm, RejectedStep, StepLog
from .coupling import NS_PER_S, Coupling, to_ns
from .energy import EnergyConfig, EnergyConserving
from .gauss_seidel import GaussSeidel, GaussSeidelConfig
from .interface_jacobian import InterfaceJacobian, InterfaceJacobianConfig
from .iterative import Iterative, IterativeConfig
from .jacobi import Jacobi, JacobiConfig

#: algorithm name -> (config class, algorithm class)
ALGORITHMS: dict[str, tuple[type, type[Algorithm]]] = {
    JacobiConfig.name: (JacobiConfig, Jacobi),
    GaussSeidelConfig.name: (GaussSeidelConfig, GaussSeidel),
    EnergyConfig.name: (EnergyConfig, EnergyConserving),
    IterativeConfig.name: (IterativeConfig, Iterative),
    InterfaceJacobianConfig.name: (InterfaceJacobianConfig, InterfaceJacobian),
}

__all__ = [
    "ALGORITHMS",
    "NS_PER_S",
    "Algorithm",
    "Coupling",
    "EnergyConfig",
    "EnergyConserving",
    "FixedStepAlgorithm",
    "GaussSeidel",
    "GaussSeidelConfig",
    "InterfaceJacobian",
    "InterfaceJacobianConfig",
    "Iterative",
    "IterativeConfig",
    "Jacobi",
    "JacobiConfig",
    "RejectedStep",
    "StepLog",
    "to_ns",
]
