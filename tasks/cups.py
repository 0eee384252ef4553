"""Shared cup geometry of StackCups-v1 and PlaceCups-v1."""

from __future__ import annotations

import math

import torch

from mani_skill.utils.structs.pose import Pose

from .base import quat_yaw, top_down_grasp


def cup_body_grasp(cup: Pose, height: float, closing_offset: float = math.pi / 2) -> Pose:
    """Top-down grasp across a cup's body, 1.5 cm below its rim.

    ``closing_offset`` is the closing direction relative to the cup's local x (a mug's handle
    points along +x, so closing along its local y keeps the fingers off the handle).
    """
    center = cup.p.clone()
    center[:, 2] += height - 0.015
    return top_down_grasp(center, quat_yaw(cup.q) + closing_offset)


def is_upright(pose: Pose, max_tilt_deg: float = 15.0) -> torch.Tensor:
    """(B,) the pose's local z axis is within ``max_tilt_deg`` of world z."""
    w, x, y, _ = pose.q.unbind(-1)
    z_z = 1 - 2 * (x * x + y * y)  # world-z component of the local z axis
    return z_z >= math.cos(math.radians(max_tilt_deg))
