"""StackCups-v1: put the small cup into the cup of a named colour."""

from __future__ import annotations

import math

import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from . import builders
from .base import GraspTaskEnv, gather_pose, sample_separated_xy, yaw_quat
from .cups import cup_body_grasp, is_upright

CUP_COLORS = {
    "red": (0.85, 0.1, 0.1, 1.0),
    "blue": (0.1, 0.25, 0.85, 1.0),
    "green": (0.1, 0.7, 0.2, 1.0),
}


@register_env("StackCups-v1", max_episode_steps=200)
class StackCupsEnv(GraspTaskEnv):
    """
    **Task Description:**
    Mirrors RLBench *stack cups*. A small white cup (6 cm wide) and three larger cups of different
    colours stand on the table. Grasp the small cup across its body and drop it into the larger
    cup of the named colour. The small cup clears the large cup's inner wall by 5 mm per side.

    **Randomizations:**
    - the xy position and yaw of every cup (at least 11 cm apart)
    - which large cup is the goal (the variation); the instruction's wording (3 templates)

    **Success Conditions:**
    - the small cup stands upright (within 15 deg) inside the goal cup, on its bottom
    - the small cup is static and not grasped
    """

    VARIATIONS = tuple(CUP_COLORS)
    DESCRIPTIONS = (
        "stack the white cup on top of the {variation} cup",
        "put the small cup into the {variation} cup",
        "place the white cup inside the {variation} cup",
    )
    BIG_R, BIG_H, SMALL_R, SMALL_H = 0.039, 0.07, 0.030, 0.06
    WALL, BOTTOM = 0.004, 0.006

    def _build_objects(self):
        self.big_cups = [
            builders.build_cup(self.scene, f"{n}_cup", self.BIG_R, self.BIG_H, c, wall=self.WALL, bottom=self.BOTTOM)
            for n, c in CUP_COLORS.items()
        ]
        self.small_cup = builders.build_cup(self.scene, "white_cup", self.SMALL_R, self.SMALL_H, (0.92, 0.92, 0.9, 1.0),
                                            wall=self.WALL, bottom=self.BOTTOM, density=400.0)

    def _place_objects(self, env_idx, options):
        b = len(env_idx)
        cups = [self.small_cup, *self.big_cups]
        xy = sample_separated_xy(b, len(cups), (-0.12, -0.22), (0.12, 0.22), 0.11)
        for i, cup in enumerate(cups):
            p = torch.cat([xy[:, i], torch.zeros(b, 1)], -1)
            cup.set_pose(Pose.create_from_pq(p=p, q=yaw_quat(torch.rand(b) * 2 * math.pi)))

    def _target_actors(self):
        return [self.small_cup], torch.zeros(self.num_envs, dtype=torch.long, device=self.device)

    def _goal_cup(self) -> Pose:
        return gather_pose(self.big_cups, self.variation_index)

    def reference_grasp(self) -> Pose:
        return cup_body_grasp(self.small_cup.pose, self.SMALL_H)

    def placement_waypoints(self):
        goal, q = self._goal_cup().p, self.small_cup.pose.q
        rim = goal + torch.tensor([0, 0, self.BIG_H], device=self.device)
        return [Pose.create_from_pq(p=rim + torch.tensor([0, 0, 0.05], device=self.device), q=q),
                Pose.create_from_pq(p=rim + torch.tensor([0, 0, 0.01], device=self.device), q=q)]

    def _is_placed(self):
        small, goal = self.small_cup.pose, self._goal_cup()
        rel = small.p - goal.p
        inside = torch.linalg.norm(rel[:, :2], dim=-1) <= self.BIG_R - self.WALL - self.SMALL_R + 0.003
        on_bottom = rel[:, 2].abs() <= self.BOTTOM + 0.005
        return inside & on_bottom & is_upright(small)
