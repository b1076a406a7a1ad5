"""The soft layer of the paper: FE C-, I- and R-fields, the penalty contact interface, statics and dynamics."""
from .calibration import CalibrationResult, calibrate_width, fit_exponent, table1_deformations
from .contact import ContactModes, ContactResult, ContactState, DiscMotion, NodeMotion, evaluate_contact
from .fields import mass_matrix, plane_stress_matrix, rayleigh_damping, stiffness_matrix
from .interface import ConvergenceError
from .mesh import QuadMesh
from .model import CondensedOperator, LayerModel
from .parameters import ContactParameters, LayerParameters
from .statics import StaticSolution, solve_static
from .validity import MAX_INDENTATION, LayerEdgeWarning, ModelRangeError

__all__ = [
    "CalibrationResult", "calibrate_width", "fit_exponent", "table1_deformations",
    "ContactModes", "ContactResult", "ContactState", "DiscMotion", "NodeMotion", "evaluate_contact",
    "mass_matrix", "plane_stress_matrix", "rayleigh_damping", "stiffness_matrix",
    "ConvergenceError", "QuadMesh", "CondensedOperator", "LayerModel",
    "ContactParameters", "LayerParameters", "StaticSolution", "solve_static",
    "MAX_INDENTATION", "LayerEdgeWarning", "ModelRangeError",
]
