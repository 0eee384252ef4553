"""PlaceCups-v2: hang 1, 2 or 3 mugs by their handles on the spokes of a mug tree.

Compared with ``rlbench/tasks/place_cups.py`` (stepjam/RLBench): a mug tree (a post on a base with
three spokes angled upward) and three mugs with closed handle loops; the variation is how many mugs
to place (RLBench's three: 1, 2 or 3), the tree's base turned up to +-90 deg. A mug goes on only
when grasped so that its handle can be slid onto a spoke: the spoke must pass through the loop's
opening, so the mug is carried with its handle beside the spoke and moved along it.
"""

from __future__ import annotations

import math

import sapien
import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from . import builders
from .base import GraspTaskEnv, quat_yaw, sample_separated_xy, wrap_angle, yaw_quat
from .cups import cup_body_grasp

MUG_COLOR = (0.85, 0.85, 0.8, 1.0)
TREE_COLOR = (0.55, 0.38, 0.2, 1.0)


@register_env("PlaceCups-v2", max_episode_steps=600)
class PlaceCupsV2Env(GraspTaskEnv):
    """
    **Task Description:**
    Mirrors RLBench *place cups*. Three mugs (5.6 cm wide, 8 cm tall, a closed handle loop with a
    2 x 4 cm opening) stand on the table next to a mug tree: a 15 cm post on a base, with three
    spokes (9 mm thick, 7 cm long, 20 deg upward) 120 deg apart. Grasp a mug across its body (clear
    of the handle), carry it with its handle beside a free spoke and slide the handle onto the
    spoke; repeat until the named number of mugs hang on the tree.

    **Randomizations:**
    - the mugs' xy positions and yaws; the tree's xy position and yaw (+-90 deg)
    - how many mugs to place (the variation: 1, 2 or 3); the instruction's wording (RLBench's 4 templates)

    **Success Conditions:**
    - at least the named number of mugs hang on the tree: a spoke passes through the mug's handle
      opening (tested in the mug's frame) and the mug's base is off the table
    - no mug is grasped, the hanging mugs are static
    """

    VARIATIONS = ("1", "2", "3")
    MAX_GRASPS = 3
    REST_STEPS = 20  # a released mug swings on its spoke for about a second
    DESCRIPTIONS = (  # RLBench's four (``place_cups.py``), for 2 and 3 mugs
        "place {variation} cups on the cup holder",
        "pick up {variation} cups and place them on the holder",
        "move {variation} cups from the table to the mug tree",
        "pick up {variation} mugs and slide their handles onto the cup holder spokes",
    )
    ONE_MUG_DESCRIPTIONS = (  # and for 1
        "place 1 cup on the cup holder",
        "pick up one cup and put it on the mug tree",
        "move 1 mug from the table to the cup holder",
        "pick up one cup and slide its handle onto a spoke on the mug holder",
    )
    MUG_R, MUG_H = 0.028, 0.08
    HANDLE_T = 0.004
    HANDLE_OPENING = 0.02  # across (the spoke is 9 mm: 5.5 mm a side)
    HANDLE_Z = (0.3 * MUG_H, 0.9 * MUG_H)  # the arms' centres; the opening is HANDLE_T inside them
    POST_HALF, POST_H = 0.01, 0.15
    SPOKE_R, SPOKE_LEN, SPOKE_Z, SPOKE_TILT = 0.0045, 0.07, 0.12, math.radians(20.0)
    SPOKE_YAWS = (0.0, 2 * math.pi / 3, 4 * math.pi / 3)
    BASE_HALF, BASE_H = 0.05, 0.01
    HANG_AT = 0.045  # m along a spoke from the post's axis, where the expert hangs a handle
    OFF_TABLE = 0.02  # a hanging mug's base is at least this high
    CLEAR = 0.03  # m a carried mug's base passes over the post's top

    def _build_objects(self):
        handle = builders.mug_handle_boxes(self.MUG_R, *self.HANDLE_Z, opening=self.HANDLE_OPENING, t=self.HANDLE_T)
        self.mugs = [builders.build_cup(self.scene, f"mug_{k}", self.MUG_R, self.MUG_H, MUG_COLOR, handle=handle)
                     for k in range(3)]
        tree = self.scene.create_actor_builder()
        builders.add_boxes(tree, [builders.Box((0, 0, self.BASE_H / 2), (self.BASE_HALF, self.BASE_HALF, self.BASE_H / 2)),
                                  builders.Box((0, 0, self.POST_H / 2), (self.POST_HALF, self.POST_HALF, self.POST_H / 2))],
                           TREE_COLOR)
        for yaw in self.SPOKE_YAWS:
            pose = sapien.Pose(p=list(self._spoke_point_local(yaw, self.SPOKE_LEN / 2)), q=builders.yaw_pitch_quat(yaw, -self.SPOKE_TILT))
            tree.add_cylinder_collision(pose=pose, radius=self.SPOKE_R, half_length=self.SPOKE_LEN / 2)
            tree.add_cylinder_visual(pose=pose, radius=self.SPOKE_R, half_length=self.SPOKE_LEN / 2,
                                     material=builders.material(TREE_COLOR))
        tree.initial_pose = sapien.Pose(p=[0, 0.6, 0])
        self.tree = tree.build_kinematic(name="mug_tree")

    def _spoke_point_local(self, yaw: float, s: float) -> tuple[float, float, float]:
        """A point ``s`` m along the spoke at ``yaw`` from the post's axis, in the tree's frame."""
        c = math.cos(self.SPOKE_TILT)
        return (s * c * math.cos(yaw), s * c * math.sin(yaw), self.SPOKE_Z + s * math.sin(self.SPOKE_TILT))

    def _place_objects(self, env_idx, options):
        b = len(env_idx)
        side = torch.where(torch.rand(b) < 0.5, -1.0, 1.0)
        tree_xy = torch.stack([-0.06 + torch.rand(b) * 0.08, side * (0.13 + torch.rand(b) * 0.05)], -1)
        yaw = (torch.rand(b) - 0.5) * math.pi
        self.tree.set_pose(Pose.create_from_pq(p=torch.cat([tree_xy, torch.zeros(b, 1)], -1), q=yaw_quat(yaw)))
        xy = sample_separated_xy(b, len(self.mugs), (-0.14, 0.0), (0.12, 0.17), 0.115)
        xy[:, :, 1] *= -side[:, None]
        for mug, p in zip(self.mugs, xy.unbind(1)):
            mug.set_pose(Pose.create_from_pq(p=torch.cat([p, torch.zeros(b, 1)], -1), q=yaw_quat(torch.rand(b) * 2 * math.pi)))

    # ------------------------------------------------------------------ the tree's geometry
    def spokes(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 3, 3) world points of the spokes' roots (on the post's axis) and (B, 3, 3) their unit
        directions (upward, outward)."""
        tree = self.tree.pose
        yaw = quat_yaw(tree.q)
        roots, dirs = [], []
        for s_yaw in self.SPOKE_YAWS:
            a = yaw + s_yaw
            c = math.cos(self.SPOKE_TILT)
            dirs.append(torch.stack([c * torch.cos(a), c * torch.sin(a), torch.full_like(a, math.sin(self.SPOKE_TILT))], -1))
            roots.append(tree.p + torch.tensor([0.0, 0.0, self.SPOKE_Z], device=self.device))
        return torch.stack(roots, 1), torch.stack(dirs, 1)

    def handle_on_spoke(self) -> torch.Tensor:
        """(B, mugs, spokes) bool: the spoke's axis crosses the mug's handle plane (its local y = 0)
        inside the handle's opening, within the spoke's length (cached on the mugs' and the tree's
        poses)."""
        return self.cached_on_poses("handle_on_spoke", (*self.mugs, self.tree), self._handle_on_spoke)

    def _handle_on_spoke(self) -> torch.Tensor:
        roots, dirs = self.spokes()
        raw = torch.stack([m.pose.raw_pose for m in self.mugs], 1)  # (B, mugs, 7)
        b, n = raw.shape[:2]
        m = Pose.create(raw.reshape(-1, 7)).to_transformation_matrix().reshape(b, n, 4, 4)
        r, p = m[:, :, None, :3, :3], m[:, :, None, :3, 3]  # (B, mugs, 1, ...)
        o = ((roots[:, None] - p)[..., None, :] @ r).squeeze(-2)  # the roots in each mug's frame (B, mugs, spokes, 3)
        d = (dirs[:, None, :, None, :] @ r).squeeze(-2)
        crosses = d[..., 1].abs() > 1e-3
        s = -o[..., 1] / torch.where(crosses, d[..., 1], torch.ones_like(d[..., 1]))
        x = o + s[..., None] * d
        lo, hi = self.HANDLE_Z[0] + self.HANDLE_T, self.HANDLE_Z[1] - self.HANDLE_T
        inside = ((x[..., 0] > self.MUG_R) & (x[..., 0] < self.MUG_R + self.HANDLE_OPENING)
                  & (x[..., 2] > lo) & (x[..., 2] < hi))
        return crosses & (s > self.POST_HALF) & (s < self.SPOKE_LEN) & inside

    def hanging(self) -> torch.Tensor:
        """(B, mugs) bool: the mug hangs on a spoke by its handle, its base off the table."""
        base_z = torch.stack([m.pose.p[:, 2] for m in self.mugs], 1)
        return self.handle_on_spoke().any(-1) & (base_z > self.OFF_TABLE)

    @property
    def task_description(self) -> list[str]:
        return [(self.ONE_MUG_DESCRIPTIONS if v == 0 else self.DESCRIPTIONS)[d].format(variation=self.VARIATIONS[v])
                for v, d in zip(self.variation_index.tolist(), self.description_index.tolist())]

    @property
    def mugs_to_place(self) -> torch.Tensor:
        return self.variation_index.to(self.device) + 1

    # ------------------------------------------------------------------ grasp interface
    def _target_actors(self):
        # The first mug (in a fixed order) that does not hang yet: after each release the next.
        return self.mugs, (~self.hanging()).float().argmax(-1)

    @property
    def grasps_needed(self) -> torch.Tensor:
        """(B,) how many pick-and-place grasps the episode still needs."""
        return (self.mugs_to_place - self.hanging().sum(-1)).clamp(min=0)

    def reference_grasp(self) -> Pose:
        return cup_body_grasp(self.target_actor_pose, self.MUG_H)

    def _free_spoke(self) -> torch.Tensor:
        """(B,) the free spoke (no handle on it) whose tip is nearest the robot's base (the easiest
        reach; the later mugs take the spokes left)."""
        roots, dirs = self.spokes()
        taken = self.handle_on_spoke().any(1)  # (B, spokes)
        tips = roots[..., :2] + self.SPOKE_LEN * dirs[..., :2]
        base = self.agent.robot.pose.p[:, None, :2]
        reach = torch.linalg.norm(tips - base, dim=-1)
        return torch.where(taken, torch.full_like(reach, 9.0), reach).argmin(-1)

    def mug_on_spoke(self, spoke: torch.Tensor, s: float, drop: float = 0.0, reference_yaw=None) -> Pose:
        """(B) the mug's pose with its handle's opening centred ``s`` m along ``spoke``'s axis
        (then lowered ``drop`` m): upright, its handle across the spoke, of the two ways round the
        one nearer ``reference_yaw`` (default: the target mug's yaw now)."""
        roots, dirs = self.spokes()
        i = torch.arange(self.num_envs, device=self.device)
        root, u = roots[i, spoke], dirs[i, spoke]
        across = torch.atan2(u[:, 1], u[:, 0]) + math.pi / 2
        now = quat_yaw(self.target_actor_pose.q) if reference_yaw is None else reference_yaw
        yaw = torch.where(wrap_angle(now - across).abs() <= math.pi / 2, across, across + math.pi)
        x_axis = torch.stack([torch.cos(yaw), torch.sin(yaw), torch.zeros_like(yaw)], -1)
        p = root + s * u - (self.MUG_R + self.HANDLE_OPENING / 2) * x_axis
        p[:, 2] -= sum(self.HANDLE_Z) / 2 + drop
        return Pose.create_from_pq(p=p, q=yaw_quat(yaw))

    def placement_waypoints(self):
        k = self._free_spoke()
        # Straight up where it is to over the post's top (a traverse lower swept the mug into the
        # post or a hanging mug), across to over the spoke's tip, down to it, then along the spoke
        # until the handle is on it, and 12 mm down onto it.
        entry = self.mug_on_spoke(k, self.SPOKE_LEN + 0.03)
        mug = self.target_actor_pose
        safe = torch.full_like(mug.p[:, 2:], self.POST_H + self.CLEAR)
        up = Pose.create_from_pq(p=torch.cat([mug.p[:, :2], safe], -1), q=mug.q)
        over = Pose.create_from_pq(p=torch.cat([entry.p[:, :2], safe], -1), q=entry.q)
        return [up, over, entry, self.mug_on_spoke(k, self.HANG_AT), self.mug_on_spoke(k, self.HANG_AT, drop=0.012)]

    def _is_placed(self):
        return self.hanging().sum(-1) >= self.mugs_to_place

    def evaluate(self):
        placed = self._is_placed()
        hanging = self.hanging()
        grasped = self.any_grasped(self.mugs)  # any mug: the target moves on once a held mug hangs
        static = torch.stack([m.is_static(lin_thresh=1e-2, ang_thresh=0.5) for m in self.mugs], 1)
        return {
            "success": placed & ~grasped & (static | ~hanging).all(-1),
            "is_placed": placed,
            "is_grasped": grasped,
            "is_static": (static | ~hanging).all(-1),
            "mugs_hanging": hanging.sum(-1),
        }

