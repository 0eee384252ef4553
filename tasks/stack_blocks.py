"""StackBlocks-v1: stack a block of a named colour squarely on top of another block."""

from __future__ import annotations

import math

import sapien
import torch

from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from .base import GraspTaskEnv, gather_pose, nearest_symmetric_yaw, quat_yaw, sample_separated_xy, top_down_grasp, wrap_angle, yaw_quat

COLORS = {
    "red": (0.85, 0.1, 0.1, 1.0),
    "green": (0.1, 0.7, 0.2, 1.0),
    "blue": (0.1, 0.25, 0.85, 1.0),
    "yellow": (0.9, 0.8, 0.1, 1.0),
}


def block_grasp(block: Pose, half: float) -> Pose:
    """Top-down grasp of a cube 1.5 cm below its top, closing on a pair of opposite faces (any
    multiple of 90 deg of its yaw: the one nearest the hand's home turn)."""
    center = block.p.clone()
    center[:, 2] += half - 0.015
    return top_down_grasp(center, nearest_symmetric_yaw(quat_yaw(block.q), math.pi / 2, -math.pi / 2))


@register_env("StackBlocks-v1", max_episode_steps=200)
class StackBlocksEnv(GraspTaskEnv):
    """
    **Task Description:**
    Mirrors RLBench *stack blocks*. Four 4 cm blocks of different colours stand on the table.
    Pick the block of the named colour and stack it on top of the named base block, aligned.

    **Randomizations:**
    - the xy position and yaw of every block (at least 9 cm apart, so the gripper fits between)
    - which colour is picked (the variation) and which other block is the base
    - the instruction's wording (3 templates)

    **Success Conditions:**
    - the picked block rests on the base block: centre within 1 cm of the base's axis in xy
      and one block height above it (+-5 mm)
    - the picked block is static and not grasped
    """

    VARIATIONS = tuple(COLORS)
    DESCRIPTIONS = (
        "stack the {variation} block on top of the {base} block",
        "place the {variation} cube onto the {base} cube",
        "put the {variation} block on the {base} block",
    )
    HALF = 0.02
    XY_TOLERANCE = 0.01

    def _build_objects(self):
        self.blocks = [
            actors.build_cube(self.scene, half_size=self.HALF, color=c, name=f"{n}_block",
                              initial_pose=sapien.Pose(p=[0, 0, 1.0 + i]))
            for i, (n, c) in enumerate(COLORS.items())
        ]

    def _place_objects(self, env_idx, options):
        b = len(env_idx)
        if not hasattr(self, "base_index"):
            self.base_index = torch.zeros(self.num_envs, dtype=torch.long)
        offset = torch.randint(1, len(self.blocks), (b,))
        self.base_index[env_idx] = (self.variation_index[env_idx] + offset) % len(self.blocks)
        xy = sample_separated_xy(b, len(self.blocks), (-0.12, -0.2), (0.12, 0.2), 0.09)
        for i, block in enumerate(self.blocks):
            p = torch.zeros(b, 3)
            p[:, :2] = xy[:, i]
            p[:, 2] = self.HALF
            block.set_pose(Pose.create_from_pq(p=p, q=yaw_quat(torch.rand(b) * math.pi / 2)))

    def _description_fields(self, b):
        return {"variation": self.VARIATIONS[int(self.variation_index[b])],
                "base": self.VARIATIONS[int(self.base_index[b])]}

    def _target_actors(self):
        return self.blocks, self.variation_index

    def _base_pose(self) -> Pose:
        return gather_pose(self.blocks, self.base_index)

    def reference_grasp(self) -> Pose:
        return block_grasp(self.target_actor_pose, self.HALF)

    def placement_waypoints(self):
        target, base = self.target_actor_pose, self._base_pose()
        yaw_t = quat_yaw(target.q)
        yaw = yaw_t + wrap_angle(quat_yaw(base.q) - yaw_t, math.pi / 2)
        q = yaw_quat(yaw)
        top = base.p + torch.tensor([0.0, 0.0, 2 * self.HALF], device=self.device)
        return [
            Pose.create_from_pq(p=top + torch.tensor([0.0, 0.0, 0.06], device=self.device), q=q),
            Pose.create_from_pq(p=top + torch.tensor([0.0, 0.0, 0.004], device=self.device), q=q),
        ]

    def _is_placed(self):
        offset = self.target_actor_pose.p - self._base_pose().p
        xy_ok = torch.linalg.norm(offset[:, :2], dim=-1) <= self.XY_TOLERANCE
        z_ok = (offset[:, 2] - 2 * self.HALF).abs() <= 0.005
        return xy_ok & z_ok

