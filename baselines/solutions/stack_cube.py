"""StackCube-v1: the grasp and the phases of ManiSkill's motion-planning solution
(``mani_skill/examples/motionplanning/panda/solutions/``), for :class:`~ms_graspcorrect.baselines.solution_policies.SolutionPolicy` ``p``."""

from __future__ import annotations

import numpy as np
import sapien
from transforms3d.euler import euler2quat
from mani_skill.examples.motionplanning.base_motionplanner.utils import get_actor_obb

from .common import CLOSED, OPEN, sp


def grasp(p) -> sapien.Pose:
    grasp_pose = p._top_down_grasp(get_actor_obb(p.base.cubeA))
    # the solution's search for a reachable grasp about the tool axis: 0, -0, +90, -90 deg
    angles = np.repeat(np.arange(0, np.pi * 2 / 3, np.pi / 2), 2)
    angles[1::2] *= -1
    for angle in angles:
        candidate = grasp_pose * sapien.Pose(q=euler2quat(0, 0, angle))
        if p._screw(candidate) is not None:
            return candidate
    return grasp_pose


def phases(p) -> list:
    env = p.base
    grasp = p.grasp_pose
    lift = {}

    def lift_pose():
        lift["pose"] = sapien.Pose([0, 0, 0.1]) * p._tcp()
        return lift["pose"]

    def align_pose():
        goal = sp(env.cubeB.pose) * sapien.Pose([0, 0, float(env.cube_half_size[2] * 2)])
        offset = goal.p - sp(env.cubeA.pose).p
        start = lift["pose"] if "pose" in lift else lift_pose()
        return sapien.Pose(start.p + offset, start.q)

    return [
        *p._close_on(grasp),
        p._move("lift", lift_pose, CLOSED),
        p._move("stack", align_pose, CLOSED),
        p._grip("open", OPEN),
    ]
