"""GCBC inference: the goal-conditioned diffusion policy's model, its geometry and config, checkpoint
reading and the policy the correction hook calls (training it is :mod:`ms_graspcorrect.training`)."""

from .checkpoint import load_policy, read_checkpoint
from .policy import GCBCPolicy

__all__ = ["GCBCPolicy", "load_policy", "read_checkpoint"]
