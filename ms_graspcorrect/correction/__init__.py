"""The GraspCorrect hook: trigger at the grasp moment, the three stages, fail-safe execution."""

from .control import SUPPORTED_CONTROL_MODES, control_action
from .grasp_prior import GraspPrior, fit_prior
from .config import CorrectionConfig
from .hook import GraspCorrect
from .records import CorrectionRecord
from .stability import ObjectModel, StabilityConfig, assess
from .target import STOCK_DESCRIPTIONS, grasp_target
from .trigger import GraspTrigger, TriggerConfig
from .routes import CorrectionContext, GCBCRoute, GeometricRoute, OracleRoute, make_route
from .vector import CPUSlot, HookedCPUEnv, make_vector_env

__all__ = ["CPUSlot", "HookedCPUEnv", "CorrectionConfig", "CorrectionContext", "CorrectionRecord", "GCBCRoute", "GeometricRoute", "GraspCorrect",
           "GraspPrior", "GraspTrigger", "ObjectModel", "StabilityConfig", "TriggerConfig", "assess", "fit_prior", "OracleRoute", "STOCK_DESCRIPTIONS", "SUPPORTED_CONTROL_MODES", "control_action",
           "grasp_target", "make_route", "make_vector_env"]
