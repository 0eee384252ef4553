"""PlugCharger-v1: the grasp and the phases of ManiSkill's motion-planning solution
(``mani_skill/examples/motionplanning/panda/solutions/``), for :class:`~ms_graspcorrect.baselines.solution_policies.SolutionPolicy` ``p``."""

from __future__ import annotations

import numpy as np
import sapien
import trimesh
from transforms3d.euler import euler2quat

from .common import CLOSED, sp


def grasp(p) -> sapien.Pose:
    env = p.base
    obb = trimesh.primitives.Box(
        extents=np.array(env._base_size) * 2,
        transform=sp(env.charger_base_pose).to_transformation_matrix(),
    )
    target_closing = sp(env.agent.tcp.pose).to_transformation_matrix()[:3, 1]
    grasp_pose = p._top_down_grasp(obb, target_closing=target_closing)
    return grasp_pose * sapien.Pose(q=euler2quat(0, np.deg2rad(15), 0))


def phases(p) -> list:
    env = p.base
    grasp = p.grasp_pose
    state = {}

    def pre_insert():
        in_hand = sp(env.charger.pose).inv() * p._tcp()
        goal = sp(env.goal_pose)
        state["pre_insert"] = goal * sapien.Pose([-0.05, 0.0, 0.0]) * in_hand
        state["insert"] = goal * in_hand
        return state["pre_insert"]

    return [
        *p._close_on(grasp),
        p._move("pre_insert", pre_insert, CLOSED),
        p._move("pre_insert_settle", lambda: state["pre_insert"], CLOSED, refine_steps=5),
        p._move("insert", lambda: state["insert"], CLOSED),
    ]
