"""StackCups-v2: nest the two other cups into the cup of a named colour, one grasp each.

Compared with ``rlbench/tasks/stack_cups.py`` (stepjam/RLBench): three identical tapered cups,
the target (``cup2``) in the variation's colour (RLBench's 20), the other two in random other
colours; success when both other cups are inside the target (its ``success`` proximity sensor) and
nothing is grasped. Here the cups are cones of tilted box segments, so that identical cups nest.
"""

from __future__ import annotations

import math

import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from . import builders
from .base import GraspTaskEnv, gather_pose, sample_separated_xy, yaw_quat
from .colors import RLBENCH_COLORS, paint
from .cups import cup_body_grasp


@register_env("StackCups-v2", max_episode_steps=450)
class StackCupsV2Env(GraspTaskEnv):
    """
    **Task Description:**
    Mirrors RLBench *stack cups*. Three identical tapered cups (5 cm across the base, 7.2 cm
    across the rim, 7.5 cm tall) stand on the table, one in the named colour. Grasp each of the
    other two across its body and drop it into the named cup (the second into the first): two
    grasps.

    **Randomizations:**
    - the cups' xy positions and yaws (at least 12 cm apart)
    - the target colour (the variation, one of RLBench's 20), which cup is the target, the other two
      cups' colours; the instruction's wording (RLBench's 6 templates)

    **Success Conditions:**
    - both other cups are inside the target: their bases below the target's rim and their axes
      within 8 mm of the target's axis
    - no cup is grasped, the nested cups are static
    """

    VARIATIONS = tuple(RLBENCH_COLORS)
    DESCRIPTIONS = (  # RLBench's six
        "stack the other cups on top of the {variation} cup",
        "place two of the cups onto the odd cup out",
        "put the remaining two cups on top of the {variation} cup",
        "pick up and set the cups down into the {variation} cup",
        "create a stack of cups with the {variation} cup as its base",
        "keeping the {variation} cup on the table, stack the other two onto it",
    )
    MAX_GRASPS = 2
    REST_STEPS = 10
    BOTTOM_R, TOP_R, HEIGHT, WALL, BOTTOM = 0.025, 0.036, 0.075, 0.003, 0.005
    AXIS_TOLERANCE = 0.008
    # How much higher each nested cup's base rests, measured by dropping a cup into another
    # (25.2-25.7 mm over 3 seeds; the cone alone would give 19 mm: the 16-sided wall's flats and
    # the base's edge stand it higher). tests/test_stack_cups_v2.py keeps it within 3 mm.
    NEST_STEP = 0.0255
    CLEAR = 0.04

    def _build_objects(self):
        self.cups = [builders.build_tapered_cup(self.scene, f"cup_{k}", self.BOTTOM_R, self.TOP_R, self.HEIGHT,
                                                (0.8, 0.8, 0.8, 1.0), self.WALL, self.BOTTOM) for k in range(3)]

    def _place_objects(self, env_idx, options):
        b = len(env_idx)
        xy = sample_separated_xy(b, 3, (-0.12, -0.2), (0.12, 0.2), 0.12)
        for k, cup in enumerate(self.cups):
            cup.set_pose(Pose.create_from_pq(p=torch.cat([xy[:, k], torch.zeros(b, 1)], -1),
                                             q=yaw_quat(torch.rand(b) * 2 * math.pi)))
        self._before_step, self._step_moved = None, None  # at rest only after a step that moved nothing
        if not hasattr(self, "target_slot"):
            self.target_slot = torch.zeros(self.num_envs, dtype=torch.long)
        self.target_slot[env_idx] = torch.randint(3, (b,))
        names = list(RLBENCH_COLORS)
        for i in env_idx.tolist():
            target = int(self.variation_index[i])
            others = [c for c in torch.randint(len(names) - 1, (2,)).tolist()]  # as RLBench: any other colour, maybe the same
            others = [c + (c >= target) for c in others]
            for k, cup in enumerate(self.cups):
                colour = target if k == int(self.target_slot[i]) else others.pop()
                paint(cup, i, RLBENCH_COLORS[names[colour]])

    def _cup_poses(self) -> torch.Tensor:
        return torch.stack([c.pose.raw_pose for c in self.cups], 1)  # (B, 3, 7)

    def _after_control_step(self):
        """How far each cup moved over the control step (m, plus 1 - |q . q'| for the turn)."""
        super()._after_control_step()
        raw = self._cup_poses()
        prev = self._before_step if getattr(self, "_before_step", None) is not None else raw + 1.0
        self._step_moved = torch.linalg.norm(raw[..., :3] - prev[..., :3], dim=-1) + (1 - (raw[..., 3:] * prev[..., 3:]).sum(-1).abs())
        self._before_step = raw.clone()

    # ------------------------------------------------------------------ nesting
    def _others(self) -> torch.Tensor:
        """(B, 2) indices of the two cups that are not the target, in order."""
        k = torch.arange(3, device=self.device).expand(self.num_envs, 3)
        keep = k != self.target_slot.to(self.device)[:, None]
        return k[keep].reshape(self.num_envs, 2)

    def nested(self) -> torch.Tensor:
        """(B, 2) bool: each other cup (in :meth:`_others`' order) is inside the target cup."""
        raw = self._cup_poses()
        i = torch.arange(self.num_envs, device=self.device)
        target = raw[i, self.target_slot.to(self.device), :3]
        others = raw[i[:, None], self._others(), :3]
        rel = others - target[:, None]
        return (rel[..., 2] < self.HEIGHT) & (rel[..., 2] > 0.005) & (torch.linalg.norm(rel[..., :2], dim=-1) <= self.AXIS_TOLERANCE)

    @property
    def grasps_needed(self) -> torch.Tensor:
        return 2 - self.nested().sum(-1)

    # ------------------------------------------------------------------ grasp interface
    def _target_actors(self):
        # The first of the other two cups that is not in the target yet.
        others = self._others()
        first = (~self.nested()).float().argmax(-1)
        return self.cups, others[torch.arange(self.num_envs, device=self.device), first]

    def _target_cup(self) -> Pose:
        return gather_pose(self.cups, self.target_slot)

    def reference_grasp(self) -> Pose:
        return cup_body_grasp(self.target_actor_pose, self.HEIGHT)

    def placement_waypoints(self):
        cup, target = self.target_actor_pose, self._target_cup()
        stacked = self.nested().sum(-1).float()
        rest = (stacked + 1) * self.NEST_STEP  # the base's height in the target once in
        top = target.p[:, 2] + self.HEIGHT + stacked * self.NEST_STEP
        safe = (top + self.CLEAR)[:, None]
        up = Pose.create_from_pq(p=torch.cat([cup.p[:, :2], safe], -1), q=cup.q)
        over = Pose.create_from_pq(p=torch.cat([target.p[:, :2], safe], -1), q=cup.q)
        release = Pose.create_from_pq(p=torch.cat([target.p[:, :2], (target.p[:, 2] + rest + 0.01)[:, None]], -1), q=cup.q)
        return [up, over, release]

    def _is_placed(self):
        return self.nested().all(-1)

    def evaluate(self):
        placed = self._is_placed()
        grasped = self.any_grasped(self.cups)
        # At rest by the poses, not the velocities: a cup wedged in another reports solver
        # velocities (3 cm/s, 0.3 rad/s, every step) while its pose stays put to 0.1 mm.
        moved = getattr(self, "_step_moved", None)
        static = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device) if moved is None else (moved < 5e-4).all(-1)
        return {"success": placed & ~grasped & static, "is_placed": placed, "is_grasped": grasped,
                "is_static": static, "cups_nested": self.nested().sum(-1)}
