"""InsertPeg-v2: a square ring onto one of three 12 cm square spokes, at RLBench's proportions.

Compared with ``rlbench/tasks/insert_onto_square_peg.py`` (stepjam/RLBench): three square
pillars of 2.5 x 2.5 x 12 cm on a base, the target pillar random among the three, its colour one of
RLBench's 20 (``rlbench/const.py``), the other two of other colours. The ring's hole clears a
pillar by 1.8 mm a side, so it goes on only within about +-9 deg of the pillar's yaw
(25 (cos a + sin a) <= 28.6 mm: a <= 9.0 deg; dropped by hand it went on at 8 deg in 5 of 5
placements, at 9 deg in 4 of 5 and at 10 deg in none), unlike InsertPeg-v1, whose ring goes on at
any yaw.
"""

from __future__ import annotations

import math

import sapien
import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from . import builders
from .base import GraspTaskEnv, nearest_symmetric_yaw, place_fixture, quat_yaw, rotate_z, yaw_quat
from .colors import RLBENCH_COLORS, other_colours, paint
from .insert_peg import ring_wall_grasp

@register_env("InsertPeg-v2", max_episode_steps=250)
class InsertPegV2Env(GraspTaskEnv):
    """
    **Task Description:**
    Mirrors RLBench *insert onto square peg* at its proportions. A square ring (5.5 cm, a 2.86 cm
    hole) lies on the table next to a base with three square spokes (2.5 x 2.5 x 12 cm) in a row,
    of three different colours. Grasp the ring by one of its walls and put it onto the spoke of the
    named colour: the hole clears the spoke by 1.8 mm a side, so the ring must be turned to within
    about 9 deg of the spoke.

    **Randomizations:**
    - the ring's xy position and yaw; the base's xy position and yaw (+-20 deg)
    - the target colour (the variation, one of RLBench's 20), which of the three spokes is the
      target, the other two spokes' colours; the instruction's wording (3 templates)

    **Success Conditions:**
    - the ring encircles the target spoke (its centre within the clearance of the spoke's axis,
      plus 1 mm), seated (its bottom within 1.5 cm of the base's top), tilted under 10 deg
    - the ring is static and not grasped
    """

    VARIATIONS = tuple(RLBENCH_COLORS)
    DESCRIPTIONS = (  # RLBench's three
        "put the ring on the {variation} spoke",
        "slide the ring onto the {variation} colored spoke",
        "place the ring onto the {variation} spoke",
    )
    SPOKE_HALF, SPOKE_H = 0.0125, 0.12
    CLEARANCE = 0.0018  # 9 deg: 25 (cos a + sin a) <= 28.6 mm
    RING_INNER = SPOKE_HALF + CLEARANCE
    RING_OUTER, RING_HALF_H = 0.0275, 0.01
    BASE_H = 0.01
    SPOKE_SPACING = 0.075
    # 45 mm between the pads (22.5 mm a finger commanded; the fingers lag to 18-20 mm, and the
    # trigger's "open" is above 15): the jaw that goes into the 28.6 mm hole then clears the far
    # wall by about 5 mm. At v1's 0.5 (55 mm) it came down on the far wall (2 of 50 clean episodes
    # never lifted the ring); at 0.1 the fingers reached only 13 mm and the hook never triggered.
    GRASP_OPENING = 0.3
    SEATED = 0.015
    MAX_TILT_DEG = 10.0

    def _build_objects(self):
        ring = builders.square_ring_boxes(self.RING_OUTER, self.RING_INNER, self.RING_HALF_H)
        self.ring = builders.build_from_boxes(self.scene, "square_ring", ring, (0.85, 0.55, 0.15, 1.0),
                                              body_type="dynamic", density=500.0, park_at=(0, 0, 1.0))
        base = [builders.Box((0, 0, self.BASE_H / 2), (0.12, 0.03, self.BASE_H / 2))]
        self.base = builders.build_from_boxes(self.scene, "spoke_base", base, (0.45, 0.3, 0.2, 1.0), park_at=(0, 0.5, 0))
        self.spokes = []
        for k in range(3):
            s = self.scene.create_actor_builder()
            builders.add_boxes(s, [builders.Box((0, 0, self.SPOKE_H / 2), (self.SPOKE_HALF, self.SPOKE_HALF, self.SPOKE_H / 2))],
                               (0.5, 0.5, 0.5, 1.0))
            s.initial_pose = sapien.Pose(p=[0.1 * k, 0.6, 0])
            self.spokes.append(s.build_kinematic(name=f"spoke_{k}"))

    def _place_objects(self, env_idx, options):
        b = len(env_idx)
        side = place_fixture(self.base, b, (-0.02, 0.06), (0.12, 0.17), 20.0)
        base = self.base.pose
        for k, spoke in enumerate(self.spokes):
            local = torch.tensor([[(k - 1) * self.SPOKE_SPACING, 0.0, self.BASE_H]]).expand(b, 3)
            spoke.set_pose(Pose.create_from_pq(p=base.p[env_idx] + rotate_z(local, quat_yaw(base.q[env_idx])), q=base.q[env_idx]))
        if not hasattr(self, "target_slot"):
            self.target_slot = torch.zeros(self.num_envs, dtype=torch.long)
        self.target_slot[env_idx] = torch.randint(3, (b,))
        self._paint_spokes(env_idx)
        ring_xy = torch.stack([-0.08 + torch.rand(b) * 0.16, -side * (0.06 + torch.rand(b) * 0.12)], -1)
        self.ring.set_pose(Pose.create_from_pq(p=torch.cat([ring_xy, torch.full((b, 1), self.RING_HALF_H)], -1),
                                               q=yaw_quat(torch.rand(b) * math.pi / 2)))

    def _paint_spokes(self, env_idx):
        """The target spoke in the variation's colour, the other two in two other colours."""
        names = list(RLBENCH_COLORS)
        for i in env_idx.tolist():
            target = int(self.variation_index[i])
            colours = other_colours(target, 2)
            colours.insert(int(self.target_slot[i]), target)
            for k, spoke in enumerate(self.spokes):
                paint(spoke, i, RLBENCH_COLORS[names[colours[k]]])

    def _target_actors(self):
        return [self.ring], torch.zeros(self.num_envs, dtype=torch.long, device=self.device)

    def _spoke_axis(self) -> Pose:
        """World pose of the target spoke's foot (on the base's top; yaw = the base's yaw)."""
        base = self.base.pose
        x = (self.target_slot.to(self.device).float() - 1) * self.SPOKE_SPACING
        local = torch.stack([x, torch.zeros_like(x), torch.full_like(x, self.BASE_H)], -1)
        return Pose.create_from_pq(p=base.p + rotate_z(local, quat_yaw(base.q)), q=base.q)

    def reference_grasp(self) -> Pose:
        return ring_wall_grasp(self.ring.pose, self.RING_OUTER, self.RING_INNER, self.RING_HALF_H)

    def placement_waypoints(self):
        foot = self._spoke_axis()
        top = foot.p + torch.tensor([0, 0, self.SPOKE_H], device=self.device)
        ring = self.ring.pose
        q = yaw_quat(nearest_symmetric_yaw(quat_yaw(foot.q), math.pi / 2, quat_yaw(ring.q)))  # the least turn that aligns the hole
        # Straight up where it lies to above the spokes (a traverse from the lift's height swept
        # the ring into a neighbouring spoke: 4 of 50 clean episodes), over the target spoke, then
        # the ring's bottom 5 mm over its top: the jaw inside the hole cannot go lower, so the ring
        # is let go there and slides down the spoke.
        clear = 0.05 + self.RING_HALF_H
        high = torch.cat([ring.p[:, :2], top[:, 2:] + clear], -1)
        above = top + torch.tensor([0, 0, clear], device=self.device)
        release = top + torch.tensor([0, 0, 0.005 + self.RING_HALF_H], device=self.device)
        return [Pose.create_from_pq(p=high, q=ring.q), Pose.create_from_pq(p=above, q=q),
                Pose.create_from_pq(p=release, q=q)]

    def _is_placed(self):
        foot = self._spoke_axis().p
        ring = self.ring.pose
        centred = torch.linalg.norm(ring.p[:, :2] - foot[:, :2], dim=-1) <= self.CLEARANCE * math.sqrt(2) + 0.001
        seated = ring.p[:, 2] - self.RING_HALF_H - foot[:, 2] <= self.SEATED
        w, x, y, _ = ring.q.unbind(-1)
        upright = 1 - 2 * (x * x + y * y) >= math.cos(math.radians(self.MAX_TILT_DEG))
        return centred & seated & upright
