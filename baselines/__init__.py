"""Policies under test: scripted experts with seeded grasp noise."""

from .grasp_noise import GraspNoise
from .scripted_expert import EpisodeResult, ExpertConfig, ScriptedExpert
from .stock_tasks import STOCK_SPECS, grasp_spec

__all__ = ["EpisodeResult", "ExpertConfig", "GraspNoise", "STOCK_SPECS", "ScriptedExpert", "grasp_spec"]
