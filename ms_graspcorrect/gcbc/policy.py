"""The inference API of a trained GCBC checkpoint, for the correction hook.

    policy = GCBCPolicy.load("runs/gcbc_cpu/checkpoint.pt")
    a_o = policy.correct(current_rgb, goal_rgb, action)   # (7,) [p, q wxyz], robot-base frame

Images are (H, W, 3) uint8 hand-camera frames (or (B, H, W, 3)); they are resized to the
model's input size here, exactly as the training data was (:func:`resize_images`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .checkpoint import policy_from_state, read_checkpoint
from .model import GCBCModel


def resize_images(rgb: np.ndarray, size: int) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, 3, size, size) uint8 (area resize)."""
    x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2)
    if x.shape[-1] != size or x.shape[-2] != size:
        x = F.interpolate(x.float(), size=(size, size), mode="area").round().clamp(0, 255).to(torch.uint8)
    return x.contiguous()


class GCBCPolicy:
    """A :class:`GCBCModel` with its normaliser and config, taking and returning numpy arrays;
    ``tasks``: those of its training pairs, as the checkpoint records them ([] if it does not)."""

    def __init__(self, model: GCBCModel, device: str = "cpu", num_samples: int = 8, tasks: list[str] | None = None):
        self.model = model.to(device).eval()
        self.device = device
        self.num_samples = num_samples
        self.tasks = list(tasks or [])

    @classmethod
    def load(cls, checkpoint: Path | str, device: str = "cpu", num_samples: int = 8) -> GCBCPolicy:
        state = read_checkpoint(checkpoint)  # once: the weights and the tasks they were trained on
        return cls(policy_from_state(state, device), device, num_samples, cls._tasks_of(state))

    @property
    def config(self):
        return self.model.config

    @staticmethod
    def _tasks_of(state: dict) -> list[str]:
        extra = state.get("extra", {})
        seeds = extra.get("train_seeds") or extra.get("provenance", {}).get("training_seeds") or {}
        return sorted(seeds)

    def correct(self, current_rgb: np.ndarray, goal_rgb: np.ndarray, action: np.ndarray, seed: int | None = 0,
                num_samples: int | None = None, deterministic: bool = False) -> np.ndarray:
        """a^o: (7,) [p (m), q wxyz] (or (B, 7) for batched inputs) in the robot-base frame.

        ``action``: the current action a (7 or 8 values, [p, q wxyz(, gripper)]).
        """
        single = np.ndim(current_rgb) == 3
        cur, goal = (np.asarray(x)[None] if single else np.asarray(x) for x in (current_rgb, goal_rgb))
        a = torch.as_tensor(np.asarray(action, dtype=np.float32).reshape(len(cur), -1)[:, :7])
        size = self.model.config.model.image_size
        img = lambda x: resize_images(x, size).float().div_(255).to(self.device)  # noqa: E731
        out = self.model.correct(img(cur), img(goal), a.to(self.device), num_samples=num_samples or self.num_samples,
                                 seed=seed, deterministic=deterministic).cpu().numpy()
        return out[0] if single else out
