"""GCBC checkpoints: their format, and reading one into a model (what inference needs; writing
them is the trainer's, :mod:`ms_graspcorrect.training.trainer`)."""

from __future__ import annotations

from pathlib import Path

import torch

from .config import from_dict
from .model import GCBCModel

CHECKPOINT_FORMAT = "ms-graspcorrect-gcbc"
CHECKPOINT_VERSION = 1


def read_checkpoint(path: Path) -> dict:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - torch raises many types for a damaged file
        raise ValueError(f"{path}: not a readable checkpoint (corrupt or truncated?): {type(e).__name__}: {e}") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint")
    return state


def load_policy(path: Path, device: str = "cpu") -> GCBCModel:
    """The policy of a checkpoint, with its normaliser and config, in eval mode."""
    return policy_from_state(read_checkpoint(path), device)


def policy_from_state(state: dict, device: str = "cpu") -> GCBCModel:
    """The policy of a checkpoint already read with :func:`read_checkpoint`."""
    policy = GCBCModel(from_dict(state["config"]))
    policy.load_state_dict(state["model"])
    return policy.to(device).eval()
