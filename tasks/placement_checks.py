"""Placements set by hand, for testing a task's success test (and measuring how tolerant it is)."""

from __future__ import annotations

import math

import torch

from mani_skill.utils.structs.pose import Pose

from .base import quat_yaw, rotate_z, yaw_quat


def hold_still(env) -> torch.Tensor:
    """The action that keeps the arm where it is (joint targets = the present joints, jaws open)."""
    u = env.unwrapped
    qpos = u.agent.robot.get_qpos()
    return torch.cat([qpos[:, :7], torch.ones(qpos.shape[0], 1, device=qpos.device)], -1)


def settle(env, steps: int = 60) -> dict:
    """Step the env ``steps`` times holding the arm still; the last ``info``."""
    a = hold_still(env)
    info = {}
    for _ in range(steps):
        _, _, _, _, info = env.step(a)
    return info


def drop_ring_on_spoke(env, turn_deg: float = 0.0, offset=(0.0, 0.0), height: float = 0.005,
                       tilt_deg: float = 0.0, steps: int = 60) -> dict:
    """InsertPeg-v2: set the ring above the target spoke, turned ``turn_deg`` from its yaw, its
    centre ``offset`` (m, in the spoke's frame) from the spoke's axis and its bottom ``height``
    over the spoke's top (or tilted ``tilt_deg`` about its x axis), let it go, and step; the
    last ``info`` (``success``, ``is_placed``, ...)."""
    u = env.unwrapped
    foot = u._spoke_axis()
    yaw = quat_yaw(foot.q)
    local = torch.tensor([[offset[0], offset[1], 0.0]], device=u.device).expand(u.num_envs, 3)
    p = foot.p + rotate_z(local, yaw)
    p[:, 2] += u.SPOKE_H + height + u.RING_HALF_H
    q = yaw_quat(yaw + math.radians(turn_deg))
    if tilt_deg:
        t = math.radians(tilt_deg) / 2
        tilt = torch.tensor([[math.cos(t), math.sin(t), 0.0, 0.0]], device=u.device).expand(u.num_envs, 4)
        q = _quat_mul(q, tilt)
    _set_still(u.ring, Pose.create_from_pq(p=p, q=q))
    return settle(env, steps)


def hang_mug(env, mug: int, spoke: int, across: float = 0.0, turn_deg: float = 0.0, steps: int = 80) -> dict:
    """PlaceCups-v2: set mug ``mug`` with its handle on spoke ``spoke`` as the expert releases it,
    moved ``across`` m along its own x (toward its handle) and turned ``turn_deg`` about the
    vertical, let it go, and step; the last ``info``."""
    u = env.unwrapped
    k = torch.full((u.num_envs,), spoke, dtype=torch.long, device=u.device)
    pose = u.mug_on_spoke(k, u.HANG_AT, drop=0.012, reference_yaw=quat_yaw(u.mugs[mug].pose.q))
    yaw = quat_yaw(pose.q)
    p = pose.p + across * torch.stack([torch.cos(yaw), torch.sin(yaw), torch.zeros_like(yaw)], -1)
    _set_still(u.mugs[mug], Pose.create_from_pq(p=p, q=yaw_quat(yaw + math.radians(turn_deg))))
    return settle(env, steps)


def stack_blocks(env, offsets, steps: int = 60) -> dict:
    """StackBlocks-v2: set the first ``len(offsets)`` target-colour blocks one on another on the
    zone's centre, each shifted ``offsets[k]`` m (along the zone's x) from the one below (the first
    from the zone's centre), 1 mm apart, and step; the last ``info``."""
    u = env.unwrapped
    zone = u.zone.pose
    x = 0.0
    for k, dx in enumerate(offsets):
        x += dx
        local = torch.tensor([[x, 0.0, 0.0]], device=u.device).expand(u.num_envs, 3)
        p = zone.p + rotate_z(local, quat_yaw(zone.q))
        p[:, 2] = u.HALF + k * (2 * u.HALF + 0.001)
        _set_still(u.targets[k], Pose.create_from_pq(p=p, q=zone.q))
    return settle(env, steps)


def drop_cup_in_target(env, k: int, offset=(0.0, 0.0), height: float = 0.01, steps: int = 40) -> dict:
    """StackCups-v2: set the ``k``-th other cup (0 or 1) over the target cup, its axis ``offset``
    (m, world xy) from the target's and its base ``height`` over where it would rest as the
    ``k + 1``-th cup in, let it go, and step; the last ``info``."""
    u = env.unwrapped
    target = u._target_cup()
    cup = u.cups[int(u._others()[0, k])]
    p = target.p.clone()
    p[:, 0] += offset[0]
    p[:, 1] += offset[1]
    p[:, 2] += (k + 1) * u.NEST_STEP + height
    _set_still(cup, Pose.create_from_pq(p=p, q=cup.pose.q))
    return settle(env, steps)


def drop_shape_in_hole(env, shape: int, hole: int | None = None, turn_deg: float = 0.0, offset=(0.0, 0.0),
                       height: float = 0.002, steps: int = 40) -> dict:
    """SortShape-v2: set shape ``shape`` (an index into ``SHAPES``) over hole ``hole`` (its own by
    default), at the yaw that fits that hole turned by ``turn_deg``, its frame ``offset`` (m, in
    the sorter's frame) from where it fits and its base ``height`` over the lid, let it go, and
    step; the last ``info``. The shape's ``is_placed`` is ``info``'s when it is the target."""
    u = env.unwrapped
    k = torch.full((u.num_envs,), shape if hole is None else hole, dtype=torch.long, device=u.device)
    fit = u.hole_pose(k)
    yaw = quat_yaw(fit.q)
    local = torch.tensor([[offset[0], offset[1], height]], device=u.device).expand(u.num_envs, 3)
    q = yaw_quat(yaw + math.radians(turn_deg))
    _set_still(u.shapes[shape], Pose.create_from_pq(p=fit.p + rotate_z(local, yaw), q=q))
    return settle(env, steps)


def _set_still(actor, pose: Pose) -> None:
    actor.set_pose(pose)
    actor.set_linear_velocity(torch.zeros(pose.p.shape[0], 3))
    actor.set_angular_velocity(torch.zeros(pose.p.shape[0], 3))


def _quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)
