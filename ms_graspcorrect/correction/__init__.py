"""The GraspCorrect hook: trigger at the grasp moment, the three stages, fail-safe execution."""

from .control import SUPPORTED_CONTROL_MODES, control_action
from .hook import STOCK_DESCRIPTIONS, CorrectionConfig, CorrectionRecord, GraspCorrect, GraspTrigger, grasp_target
from .routes import CorrectionContext, GCBCRoute, GeometricRoute, OracleRoute, make_route
from .vector import CPUSlot, make_vector_env

__all__ = ["CPUSlot", "CorrectionConfig", "CorrectionContext", "CorrectionRecord", "GCBCRoute", "GeometricRoute", "GraspCorrect",
           "GraspTrigger", "OracleRoute", "STOCK_DESCRIPTIONS", "SUPPORTED_CONTROL_MODES", "control_action",
           "grasp_target", "make_route", "make_vector_env"]
