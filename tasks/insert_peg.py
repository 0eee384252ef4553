"""InsertPeg-v1: put a square ring onto the spoke of a named colour."""

from __future__ import annotations

import math

import sapien
import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from . import builders
from .base import GraspTaskEnv, nearest_symmetric_yaw, place_fixture, quat_yaw, rotate_z, top_down_grasp, yaw_quat

SPOKE_COLORS = {
    "red": (0.85, 0.1, 0.1, 1.0),
    "green": (0.1, 0.7, 0.2, 1.0),
    "blue": (0.1, 0.25, 0.85, 1.0),
}


def ring_wall_grasp(ring: Pose, outer_half: float, inner_half: float, half_height: float) -> Pose:
    """A square ring's grasp: across the wall facing the robot (the wall normal closest to -x),
    8 mm below its top."""
    yaw = nearest_symmetric_yaw(quat_yaw(ring.q), math.pi / 2, math.pi)
    r = (outer_half + inner_half) / 2
    center = ring.p + torch.stack([torch.cos(yaw) * r, torch.sin(yaw) * r, torch.full_like(yaw, half_height - 0.008)], -1)
    return top_down_grasp(center, yaw)


@register_env("InsertPeg-v1", max_episode_steps=200)
class InsertPegEnv(GraspTaskEnv):
    """
    **Task Description:**
    Mirrors RLBench *insert onto square peg*. A square ring (4 cm hole) lies on the table next to a
    stand with three square spokes (2.6 cm) of different colours. Grasp the ring by one of its
    walls and put it onto the spoke of the named colour. The clearance is 7 mm per side.

    **Randomizations:**
    - the ring's xy position and yaw; the stand's xy position and yaw
    - which spoke colour is the goal (the variation); the instruction's wording (3 templates)

    **Success Conditions:**
    - the ring encircles the goal spoke (its centre is within the clearance of the spoke's axis)
      and sits below the spoke's top
    - the ring is static and not grasped
    """

    VARIATIONS = tuple(SPOKE_COLORS)
    DESCRIPTIONS = (
        "put the ring on the {variation} spoke",
        "slide the square ring onto the {variation} peg",
        "place the ring around the {variation} spoke",
    )
    RING_OUTER, RING_INNER, RING_HALF_H = 0.035, 0.02, 0.01
    # Fully open (8 cm), the jaw inside the ring brushes the far inner wall on the way down and
    # pushes the ring 7-8 mm; at 0.5 (5.5 cm between the pads) it clears it.
    GRASP_OPENING = 0.5
    SPOKE_HALF, SPOKE_H, STAND_H = 0.013, 0.08, 0.01
    SPOKE_SPACING = 0.085

    def _build_objects(self):
        ring = builders.square_ring_boxes(self.RING_OUTER, self.RING_INNER, self.RING_HALF_H)
        self.ring = builders.build_from_boxes(self.scene, "square_ring", ring, (0.85, 0.55, 0.15, 1.0),
                                              body_type="dynamic", density=500.0, park_at=(0, 0, 1.0))
        s = self.scene.create_actor_builder()
        builders.add_boxes(s, [builders.Box((0, 0, self.STAND_H / 2), (0.13, 0.035, self.STAND_H / 2))],
                           (0.45, 0.3, 0.2, 1.0))
        for k, color in enumerate(SPOKE_COLORS.values()):
            x = (k - 1) * self.SPOKE_SPACING
            spoke = builders.Box((x, 0, self.STAND_H + self.SPOKE_H / 2), (self.SPOKE_HALF, self.SPOKE_HALF, self.SPOKE_H / 2))
            builders.add_boxes(s, [spoke], color)
        s.initial_pose = sapien.Pose(p=[0, 0.5, 0])
        self.stand = s.build_kinematic(name="spoke_stand")

    def _place_objects(self, env_idx, options):
        b = len(env_idx)
        # The stand's long axis stays roughly along x, so all three spokes are within reach.
        side = place_fixture(self.stand, b, (-0.02, 0.06), (0.12, 0.17), 20.0)
        ring_xy = torch.stack([-0.08 + torch.rand(b) * 0.16, -side * (0.06 + torch.rand(b) * 0.12)], -1)
        self.ring.set_pose(Pose.create_from_pq(p=torch.cat([ring_xy, torch.full((b, 1), self.RING_HALF_H)], -1),
                                               q=yaw_quat(torch.rand(b) * math.pi / 2)))

    def _target_actors(self):
        return [self.ring], torch.zeros(self.num_envs, dtype=torch.long, device=self.device)

    def _spoke_top(self) -> Pose:
        """World pose of the goal spoke's top face centre (yaw = the stand's yaw)."""
        stand = self.stand.pose
        x = (self.variation_index.float() - 1) * self.SPOKE_SPACING
        local = torch.stack([x, torch.zeros_like(x), torch.full_like(x, self.STAND_H + self.SPOKE_H)], -1)
        return Pose.create_from_pq(p=stand.p + rotate_z(local, quat_yaw(stand.q)), q=stand.q)

    def reference_grasp(self) -> Pose:
        return ring_wall_grasp(self.ring.pose, self.RING_OUTER, self.RING_INNER, self.RING_HALF_H)

    def placement_waypoints(self):
        top = self._spoke_top()
        yaw_r = quat_yaw(self.ring.pose.q)
        q = yaw_quat(nearest_symmetric_yaw(quat_yaw(top.q), math.pi / 2, yaw_r))  # least turn of the ring
        above = top.p + torch.tensor([0, 0, 0.06 + self.RING_HALF_H], device=self.device)
        release = top.p + torch.tensor([0, 0, 0.01 + self.RING_HALF_H], device=self.device)
        return [Pose.create_from_pq(p=above, q=q), Pose.create_from_pq(p=release, q=q)]

    def _is_placed(self):
        top = self._spoke_top().p
        ring = self.ring.pose.p
        # Below the top with the spoke's axis inside the hole: only possible if it encircles it.
        around = torch.linalg.norm(ring[:, :2] - top[:, :2], dim=-1) < self.RING_INNER
        below = ring[:, 2] < top[:, 2] - self.RING_HALF_H
        return around & below
