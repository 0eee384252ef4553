"""Policies under test: scripted experts with seeded grasp noise."""

from ms_graspcorrect.tasks.stock import STOCK_SPECS, grasp_spec

from .grasp_noise import GraspNoise
from .scripted_expert import EpisodeResult, ExpertConfig, ScriptedExpert

__all__ = ["EpisodeResult", "ExpertConfig", "GraspNoise", "STOCK_SPECS", "ScriptedExpert", "grasp_spec"]
