"""PlaceCups-v1: place the mug of a named colour in a socket of a cup holder."""

from __future__ import annotations

import math

import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from . import builders
from .base import GraspTaskEnv, place_fixture, quat_yaw, rotate_z, sample_separated_xy, yaw_quat
from .cups import cup_body_grasp, is_upright

MUG_COLORS = {
    "red": (0.85, 0.1, 0.1, 1.0),
    "blue": (0.1, 0.25, 0.85, 1.0),
}


@register_env("PlaceCups-v1", max_episode_steps=200)
class PlaceCupsEnv(GraspTaskEnv):
    """
    **Task Description:**
    Mirrors RLBench *place cups*. Two mugs with handles stand on the table next to a cup holder: a
    raised rack with three round sockets, each 4 mm wider than a mug on every side. Grasp the mug
    of the named colour across its body (clear of the handle) and set it into the holder's
    free socket nearest the robot, where it must stand upright on the table inside the socket.

    **Randomizations:**
    - the mugs' xy positions and yaws; the holder's xy position and yaw
    - which mug is picked (the variation); the instruction's wording (3 templates)

    **Success Conditions:**
    - the mug stands upright (within 15 deg) inside one of the holder's sockets
    - the mug is static and not grasped
    """

    VARIATIONS = tuple(MUG_COLORS)
    DESCRIPTIONS = (
        "place 1 {variation} cup on the cup holder",
        "put the {variation} mug in the cup holder",
        "set the {variation} cup into a slot of the cup holder",
    )
    MUG_R, MUG_H = 0.028, 0.07
    SOCKET_CLEARANCE = 0.004
    RACK_Z, RACK_T = 0.032, 0.012
    SOCKET_X = (-0.075, 0.0, 0.075)

    def _build_objects(self):
        self.mugs = [
            builders.build_cup(self.scene, f"{n}_mug", self.MUG_R, self.MUG_H, c, handle=True)
            for n, c in MUG_COLORS.items()
        ]
        r = self.MUG_R + self.SOCKET_CLEARANCE
        holes = [builders.disc_hole(x, 0.0, r) for x in self.SOCKET_X]
        plate = builders.holed_plate_boxes(0.23, 0.08, self.RACK_T, holes, cell=0.002, z=self.RACK_Z - self.RACK_T / 2)
        leg_h = (self.RACK_Z - self.RACK_T) / 2
        legs = [builders.Box((sx * 0.11, sy * 0.035, leg_h), (0.005, 0.005, leg_h)) for sx in (-1, 1) for sy in (-1, 1)]
        self.holder = builders.build_from_boxes(self.scene, "cup_holder", plate + legs, (0.6, 0.45, 0.3, 1.0))

    def _place_objects(self, env_idx, options):
        b = len(env_idx)
        side = place_fixture(self.holder, b, (0.03, 0.10), (0.14, 0.19), 20.0)
        xy = sample_separated_xy(b, len(self.mugs), (-0.12, 0.0), (0.12, 0.14), 0.11)
        xy[:, :, 1] *= -side[:, None]
        for i, mug in enumerate(self.mugs):
            p = torch.cat([xy[:, i], torch.zeros(b, 1)], -1)
            mug.set_pose(Pose.create_from_pq(p=p, q=yaw_quat(torch.rand(b) * 2 * math.pi)))

    def _target_actors(self):
        return self.mugs, self.variation_index

    def _sockets(self) -> torch.Tensor:
        """(B, 3, 3) world positions of the sockets' centres at the table."""
        holder = self.holder.pose
        yaw = quat_yaw(holder.q)
        out = []
        for x in self.SOCKET_X:
            local = torch.tensor([[x, 0.0, 0.0]], device=self.device).expand(self.num_envs, 3)
            out.append(holder.p + rotate_z(local, yaw))
        return torch.stack(out, 1)

    def reference_grasp(self) -> Pose:
        return cup_body_grasp(self.target_actor_pose, self.MUG_H)

    def placement_waypoints(self):
        sockets = self._sockets()
        # The socket nearest the robot's base (smallest x), every socket being free.
        goal = sockets[torch.arange(self.num_envs), sockets[:, :, 0].argmin(1)]
        q = self.target_actor_pose.q
        above = goal + torch.tensor([0, 0, self.RACK_Z + 0.05], device=self.device)
        release = goal + torch.tensor([0, 0, self.RACK_Z + 0.008], device=self.device)
        return [Pose.create_from_pq(p=above, q=q), Pose.create_from_pq(p=release, q=q)]

    def _is_placed(self):
        mug = self.target_actor_pose
        d = torch.linalg.norm(self._sockets()[:, :, :2] - mug.p[:, None, :2], dim=-1).min(1).values
        return (d <= self.SOCKET_CLEARANCE + 0.002) & (mug.p[:, 2] < 0.01) & is_upright(mug)
