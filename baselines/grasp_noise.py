"""The grasp perturbation a scripted expert executes: a seeded random offset in the TCP frame."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

MAX_POSITION = 0.05  # metres; beyond this the fingers miss every object in these tasks
MAX_YAW_DEG = 90.0
MAX_TILT_DEG = 45.0


@dataclass(frozen=True)
class GraspNoise:
    """Distribution of the offset composed onto the intended grasp ``T_exec = T_grasp * T_noise``.

    All offsets are in the TCP frame (z = approach, y = finger closing direction), so the
    position offset lies in the grasp plane and the yaw turns the hand about its approach axis.

    Attributes:
        position: radius (m) of the disc in the grasp plane the offset is drawn from, uniformly
            by area. In [0, 0.05].
        yaw_deg: the yaw about the approach axis is uniform in [-yaw_deg, yaw_deg]. In [0, 90].
        tilt_deg: the approach axis is tilted by an angle uniform in [0, tilt_deg] about a
            uniformly random axis in the grasp plane. In [0, 45].
    """

    position: float = 0.025
    yaw_deg: float = 20.0
    tilt_deg: float = 0.0

    def __post_init__(self):
        for name, value, hi in (("position", self.position, MAX_POSITION),
                                ("yaw_deg", self.yaw_deg, MAX_YAW_DEG),
                                ("tilt_deg", self.tilt_deg, MAX_TILT_DEG)):
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise TypeError(f"GraspNoise.{name} must be a finite number; got {value!r}")
            if not 0.0 <= value <= hi:
                raise ValueError(f"GraspNoise.{name} must be in [0, {hi}]; got {value}")

    @classmethod
    def none(cls) -> GraspNoise:
        return cls(0.0, 0.0, 0.0)

    @classmethod
    def scaled(cls, scale: float, base: GraspNoise | None = None) -> GraspNoise:
        """``base`` (default: the default noise) with every bound multiplied by ``scale``."""
        base = base or cls()
        return cls(base.position * scale, base.yaw_deg * scale, base.tilt_deg * scale)

    @property
    def is_zero(self) -> bool:
        return self.position == 0 and self.yaw_deg == 0 and self.tilt_deg == 0

    def sample(self, rng: np.random.Generator, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``n`` offsets: translations (n, 3) and wxyz rotations (n, 4), in the TCP frame.

        Draws the same numbers from ``rng`` whatever the bounds are, so two noise levels with the
        same seed perturb in the same directions, scaled.
        """
        u = rng.random((n, 5))
        r = self.position * np.sqrt(u[:, 0])
        phi = 2 * np.pi * u[:, 1]
        offset = np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros(n)], -1)
        yaw = np.radians(self.yaw_deg) * (2 * u[:, 2] - 1)
        tilt = np.radians(self.tilt_deg) * u[:, 3]
        tilt_axis = 2 * np.pi * u[:, 4]
        # Rotation = R_tilt (about an in-plane axis) * R_yaw (about z).
        q_yaw = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)
        q_tilt = np.stack([np.cos(tilt / 2), np.sin(tilt / 2) * np.cos(tilt_axis),
                           np.sin(tilt / 2) * np.sin(tilt_axis), 0 * tilt], -1)
        q = _quat_mul(q_tilt, q_yaw)
        return torch.as_tensor(offset, dtype=torch.float32), torch.as_tensor(q, dtype=torch.float32)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], -1)
