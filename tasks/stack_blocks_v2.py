"""StackBlocks-v2: stack 2, 3 or 4 blocks of a named colour on a target zone, among distractors.

Compared with ``rlbench/tasks/stack_blocks.py`` (stepjam/RLBench): four blocks of the target
colour and four distractors, 60 variations (RLBench's 20 colours x 2, 3 or 4 blocks), its six
instructions, a target zone on the table. RLBench's task file does not give the block's size (it
is in its scene file); RoboVerse's port of the task (``StackBlocksCfg``) makes them 5 cm cubes,
and so does this one. RLBench draws two distractor colours but paints all four distractors the
first (``colors[color_choices[int(i / 4)]]`` for i < 4); here two distractors take each.
"""

from __future__ import annotations

import math

import sapien
import torch

from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from .base import GraspTaskEnv, nearest_symmetric_yaw, quat_yaw, rotate_z, sample_separated_xy, yaw_quat
from .colors import RLBENCH_COLORS, other_colours, paint
from .stack_blocks import block_grasp

COUNTS = (2, 3, 4)
ZONE_COLOR = (0.2, 0.75, 0.3)


@register_env("StackBlocks-v2", max_episode_steps=700)
class StackBlocksV2Env(GraspTaskEnv):
    """
    **Task Description:**
    Mirrors RLBench *stack blocks*. Four 5 cm blocks of the named colour and four distractors (two
    each of two other colours) stand on the table around a square target zone. Stack the named
    number (2, 3 or 4) of the named colour's blocks into a tower on the zone, one grasp each.

    **Randomizations:**
    - the xy position and yaw of every block and of the zone (at least 10 cm apart, RLBench's
      ``min_distance``)
    - the colour (RLBench's 20) and the count (2, 3, 4): 60 variations; the distractors' two
      colours; the instruction's wording (RLBench's 6 templates)

    **Success Conditions:**
    - at least the named number of the colour's blocks form a tower: the lowest on the table with
      its centre on the zone, each next one resting on the one below (one block higher, +-1 cm)
      with its centre less than half a block from the lower one's axis
    - no block is grasped, the tower is static
    """

    VARIATIONS = tuple(f"{c}-{n}" for c in RLBENCH_COLORS for n in COUNTS)
    DESCRIPTIONS = (  # RLBench's six
        "stack {count} {colour} blocks",
        "place {count} of the {colour} cubes on top of each other",
        "pick up and set down {count} {colour} blocks on top of each other",
        "build a tall tower out of {count} {colour} cubes",
        "arrange {count} {colour} blocks in a vertical stack on the table top",
        "set {count} {colour} cubes on top of each other",
    )
    MAX_GRASPS = 4
    REST_STEPS = 10  # a block set on the tower settles (2 of 50 clean towers were still moving at the end)
    HALF = 0.025
    ZONE_HALF = 0.04
    LEVEL_TOLERANCE = 0.01
    CLEAR = 0.04  # m a carried block's bottom passes over the tower's top

    def _build_objects(self):
        self.targets = [actors.build_cube(self.scene, half_size=self.HALF, color=(1, 0, 0, 1), name=f"target_block_{k}",
                                          initial_pose=sapien.Pose(p=[0, 0, 1.0 + 0.1 * k])) for k in range(4)]
        self.distractors = [actors.build_cube(self.scene, half_size=self.HALF, color=(0, 0, 1, 1), name=f"distractor_{k}",
                                              initial_pose=sapien.Pose(p=[0.5, 0, 1.0 + 0.1 * k])) for k in range(4)]
        zone = self.scene.create_actor_builder()
        zone.add_box_visual(pose=sapien.Pose(p=[0, 0, 0.0005]), half_size=[self.ZONE_HALF, self.ZONE_HALF, 0.0005],
                            material=sapien.render.RenderMaterial(base_color=[*ZONE_COLOR, 1.0]))
        zone.initial_pose = sapien.Pose(p=[0, 0.6, 0])
        self.zone = zone.build_kinematic(name="target_zone")

    def _place_objects(self, env_idx, options):
        b = len(env_idx)
        blocks = self.targets + self.distractors
        xy = sample_separated_xy(b, len(blocks) + 1, (-0.15, -0.26), (0.15, 0.26), 0.1)
        self.zone.set_pose(Pose.create_from_pq(p=torch.cat([xy[:, 0], torch.zeros(b, 1)], -1),
                                               q=yaw_quat(torch.rand(b) * math.pi / 2)))
        for k, block in enumerate(blocks):
            p = torch.cat([xy[:, k + 1], torch.full((b, 1), self.HALF)], -1)
            block.set_pose(Pose.create_from_pq(p=p, q=yaw_quat(torch.rand(b) * math.pi / 2)))
        names = list(RLBENCH_COLORS)
        for i in env_idx.tolist():
            colour = int(self.variation_index[i]) // len(COUNTS)
            others = other_colours(colour, 2)
            for block in self.targets:
                paint(block, i, RLBENCH_COLORS[names[colour]])
            for k, block in enumerate(self.distractors):
                paint(block, i, RLBENCH_COLORS[names[others[k // 2]]])

    def _description_fields(self, b):
        colour, count = self.VARIATIONS[int(self.variation_index[b])].rsplit("-", 1)
        return {"colour": colour, "count": count}

    @property
    def blocks_to_stack(self) -> torch.Tensor:
        return torch.as_tensor(COUNTS, device=self.device)[self.variation_index.to(self.device) % len(COUNTS)]

    # ------------------------------------------------------------------ the tower
    def tower(self) -> torch.Tensor:
        """(B, 4) long: each target-colour block's level in the tower on the zone (0: on the
        zone), or -1 where it is not in it (cached on the blocks' and the zone's poses)."""
        return self.cached_on_poses("tower", (*self.targets, self.zone), self._tower)

    def _tower(self) -> torch.Tensor:
        p = torch.stack([a.pose.p for a in self.targets], 1)  # (B, 4, 3)
        zone = self.zone.pose
        local = rotate_z(p.reshape(-1, 3) - zone.p.repeat_interleave(4, 0), -quat_yaw(zone.q).repeat_interleave(4))
        on_zone = (local[:, :2].abs() <= self.ZONE_HALF).all(-1).reshape(-1, 4)
        level = torch.full(p.shape[:2], -1, dtype=torch.long, device=p.device)
        below, has_below = None, None  # (B, 2) the xy of the level below, and (B,) whether there is one
        for k in range(4):
            at_height = (p[..., 2] - (self.HALF + 2 * self.HALF * k)).abs() <= self.LEVEL_TOLERANCE
            ok = at_height & (level < 0)
            if below is None:
                ok &= on_zone
            else:
                ok &= torch.linalg.norm(p[..., :2] - below[:, None], dim=-1) < self.HALF
                ok &= has_below[:, None]
            first = ok.float().argmax(-1)
            found = ok.any(-1)
            rows = torch.arange(p.shape[0], device=p.device)
            level[rows[found], first[found]] = k
            below, has_below = p[rows, first, :2], found
        return level

    @property
    def grasps_needed(self) -> torch.Tensor:
        """(B,) how many blocks remain to be stacked."""
        return (self.blocks_to_stack - (self.tower() >= 0).sum(-1)).clamp(min=0)

    # ------------------------------------------------------------------ grasp interface
    def _target_actors(self):
        # The first target-colour block (in a fixed order) not in the tower yet.
        return self.targets, (self.tower() < 0).float().argmax(-1)

    def reference_grasp(self) -> Pose:
        return block_grasp(self.target_actor_pose, self.HALF)

    def placement_waypoints(self):
        # As RLBench's: over the zone's centre, one block higher per block already stacked.
        levels = (self.tower() >= 0).sum(-1).float()
        block, zone = self.target_actor_pose, self.zone.pose
        q = yaw_quat(nearest_symmetric_yaw(quat_yaw(zone.q), math.pi / 2, quat_yaw(block.q)))
        top = 2 * self.HALF * levels  # the tower's top
        safe = (top + self.CLEAR + 2 * self.HALF + self.HALF)[:, None]
        up = Pose.create_from_pq(p=torch.cat([block.p[:, :2], safe], -1), q=block.q)
        over = Pose.create_from_pq(p=torch.cat([zone.p[:, :2], safe], -1), q=q)
        release = Pose.create_from_pq(p=torch.cat([zone.p[:, :2], (top + self.HALF + 0.004)[:, None]], -1), q=q)
        return [up, over, release]

    def _is_placed(self):
        return (self.tower() >= 0).sum(-1) >= self.blocks_to_stack

    def evaluate(self):
        placed = self._is_placed()
        blocks = self.targets + self.distractors
        grasped = self.any_grasped(blocks)
        in_tower = self.tower() >= 0
        static = torch.stack([a.is_static(lin_thresh=1e-2, ang_thresh=0.5) for a in self.targets], 1)
        still = (static | ~in_tower).all(-1)
        return {"success": placed & ~grasped & still, "is_placed": placed, "is_grasped": grasped,
                "is_static": still, "blocks_stacked": in_tower.sum(-1)}
