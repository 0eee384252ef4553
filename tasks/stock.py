"""Stock ManiSkill tasks' facts: grasp specifications, so the same expert and hook serve them.

A *grasp spec* is what the expert needs of a task: the target's pose, a stable reference grasp and
the object's placement waypoints. This package's tasks are their own spec; stock tasks get an
adapter here, computed from the task's own state the way ManiSkill's motion-planning solutions do.
"""

from __future__ import annotations

import math
from typing import Protocol

import torch

from mani_skill.utils.structs.pose import Pose

from .base import GraspTaskEnv, nearest_symmetric_yaw, quat_yaw, top_down_grasp, wrap_angle, yaw_quat


class GraspSpec(Protocol):
    @property
    def target_actor_pose(self) -> Pose: ...

    @property
    def target_actor(self): ...  # the actor to grasp (its ``per_scene_id`` is its segmentation id)

    def reference_grasp(self) -> Pose: ...

    def placement_waypoints(self) -> list[Pose]: ...

    # Optional: ``grasp_opening`` (gripper command on the approach, default +1 = fully open) and
    # ``release`` (default True: open the jaws at the last waypoint and retreat; False: hold).


def _lift(pose: Pose, dz: float) -> Pose:
    return Pose.create_from_pq(p=pose.p + torch.tensor([0.0, 0.0, dz], device=pose.p.device), q=pose.q)


class StackCubeSpec:
    """``StackCube-v1``: top-down grasp of cubeA, release it aligned 4 mm above cubeB."""

    def __init__(self, env):
        self.env = env

    @property
    def target_actor(self):
        return self.env.cubeA

    @property
    def target_actor_pose(self) -> Pose:
        return self.env.cubeA.pose

    def reference_grasp(self) -> Pose:
        pose = self.env.cubeA.pose
        center = pose.p.clone()
        center[:, 2] += 0.005
        return top_down_grasp(center, nearest_symmetric_yaw(quat_yaw(pose.q), math.pi / 2, -math.pi / 2))

    def placement_waypoints(self) -> list[Pose]:
        a, b = self.env.cubeA.pose, self.env.cubeB.pose
        yaw_a = quat_yaw(a.q)
        q = yaw_quat(yaw_a + wrap_angle(quat_yaw(b.q) - yaw_a, math.pi / 2))
        top = Pose.create_from_pq(p=b.p + torch.tensor([0.0, 0.0, 0.04], device=b.p.device), q=q)
        return [_lift(top, 0.06), _lift(top, 0.004)]


class PegInsertionSideSpec:
    """``PegInsertionSide-v1``: top-down grasp near the peg's tail, align with the hole, push in.

    Follows ManiSkill's motion-planning solution: the peg is grasped ``half_length/2`` behind its
    centre, aligned in front of the box's hole and pushed along the hole axis.
    """

    def __init__(self, env):
        self.env = env

    @property
    def target_actor(self):
        return self.env.peg

    @property
    def target_actor_pose(self) -> Pose:
        return self.env.peg.pose

    def reference_grasp(self) -> Pose:
        env = self.env
        peg = env.peg.pose
        half_len = env.peg_half_sizes[:, 0]
        # The peg lies along its local x; grasp behind the centre, closing across the peg.
        x_axis = _rotate(peg.q, torch.tensor([1.0, 0.0, 0.0], device=peg.p.device))
        center = peg.p - x_axis * (half_len / 2)[:, None]
        yaw = quat_yaw(peg.q) + math.pi / 2
        return top_down_grasp(center, yaw)

    def placement_waypoints(self) -> list[Pose]:
        env = self.env
        goal = env.box_hole_pose  # hole centre, x pointing into the box
        peg_half = env.peg_half_sizes[:, 0]
        x_axis = _rotate(goal.q, torch.tensor([1.0, 0.0, 0.0], device=goal.p.device))
        out = []
        for back in (0.10, 0.03, -0.015):
            # Peg centre so that its head sits ``back`` metres in front of the hole.
            p = goal.p - x_axis * (peg_half + back)[:, None]
            out.append(Pose.create_from_pq(p=p, q=goal.q))
        return out


class PickCubeSpec:
    """``PickCube-v1``: top-down grasp of the cube, carry it to the goal site and hold it there
    (success needs the cube at the goal with the robot still, so the expert does not release)."""

    release = False

    def __init__(self, env):
        self.env = env

    @property
    def target_actor(self):
        return self.env.cube

    @property
    def target_actor_pose(self) -> Pose:
        return self.env.cube.pose

    def reference_grasp(self) -> Pose:
        pose = self.env.cube.pose
        return top_down_grasp(pose.p.clone(), nearest_symmetric_yaw(quat_yaw(pose.q), math.pi / 2, -math.pi / 2))

    def placement_waypoints(self) -> list[Pose]:
        cube = self.env.cube.pose
        return [Pose.create_from_pq(p=self.env.goal_site.pose.p, q=cube.q)]


class PlugChargerSpec:
    """``PlugCharger-v1``: top-down grasp of the charger's base, lift it to the receptacle's
    height from above, line the pins up 5 cm in front of the receptacle and push them in along its
    axis."""

    def __init__(self, env):
        self.env = env

    @property
    def target_actor(self):
        return self.env.charger

    @property
    def target_actor_pose(self) -> Pose:
        return self.env.charger.pose

    def reference_grasp(self) -> Pose:
        base = self.env.charger_base_pose
        center = base.p.clone()
        center[:, 2] += 0.004
        # The base is 4 x 3 cm: close across its 3 cm side (its local y).
        return top_down_grasp(center, quat_yaw(base.q) + math.pi / 2)

    def placement_waypoints(self) -> list[Pose]:
        goal = self.env.goal_pose  # the charger's pose when plugged in; pins along its +x
        x_axis = _rotate(goal.q, torch.tensor([1.0, 0.0, 0.0], device=goal.p.device))
        pre = goal.p - x_axis * 0.05
        return [Pose.create_from_pq(p=pre + torch.tensor([0.0, 0.0, 0.03], device=pre.device), q=goal.q),
                Pose.create_from_pq(p=pre, q=goal.q),
                Pose.create_from_pq(p=goal.p - x_axis * 0.02, q=goal.q),
                Pose.create_from_pq(p=goal.p, q=goal.q)]


def _rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate the vector ``v`` (3,) by (B, 4) wxyz quaternions."""
    w, xyz = q[:, :1], q[:, 1:]
    v = v.expand_as(xyz)
    t = 2 * torch.cross(xyz, v, dim=-1)
    return v + w * t + torch.cross(xyz, t, dim=-1)


STOCK_SPECS = {
    "StackCube-v1": StackCubeSpec,
    "PegInsertionSide-v1": PegInsertionSideSpec,
    "PickCube-v1": PickCubeSpec,
    "PlugCharger-v1": PlugChargerSpec,
}
#: The stock ManiSkill tasks the experts, the solution policies and the hook support, in the evaluation's order.
STOCK_TASK_IDS = tuple(STOCK_SPECS)
#: Stock tasks have no instruction: the one the hook's detection stage gets for each.
STOCK_DESCRIPTIONS = {
    "StackCube-v1": "stack the red cube on top of the green cube",
    "PickCube-v1": "pick up the cube and move it to the goal position",
    "PegInsertionSide-v1": "pick up the peg and insert it into the hole in the box",
    "PlugCharger-v1": "pick up the charger and plug it into the receptacle",
}


def grasp_spec(env) -> GraspSpec:
    """The grasp spec of an (unwrapped) env: the env itself for this package's tasks."""
    if isinstance(env, GraspTaskEnv):
        return env
    env_id = env.spec.id if getattr(env, "spec", None) is not None else type(env).__name__
    if env_id not in STOCK_SPECS:
        raise ValueError(
            f"No grasp spec for {env_id!r}. Supported: this package's tasks and {sorted(STOCK_SPECS)}."
        )
    return STOCK_SPECS[env_id](env)


def target_segmentation_id(env) -> torch.Tensor:
    """(B,) segmentation id of the object to grasp in each sub-scene of an (unwrapped) env: the
    task's own for this package's tasks, the spec's target actor's for stock tasks."""
    if isinstance(env, GraspTaskEnv):
        return env.target_segmentation_id
    return grasp_spec(env).target_actor.per_scene_id
