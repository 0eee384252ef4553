"""What the motion-planning solutions share: gripper commands, the approach, pose conversion."""

from __future__ import annotations

import numpy as np
import sapien

OPEN = 1.0
CLOSED = -1.0
FINGER_LENGTH = 0.025
DOWN = np.array([0, 0, -1])  # the solutions approach every grasp straight down
MOVE_GROUP = "panda_hand_tcp"


def sp(pose) -> sapien.Pose:
    """A batched ManiSkill pose (num_envs=1) or a sapien.Pose, as a sapien.Pose."""
    if isinstance(pose, sapien.Pose):
        return pose
    return pose.sp
