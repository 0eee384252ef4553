"""PickCube-v1: the grasp and the phases of ManiSkill's motion-planning solution
(``mani_skill/examples/motionplanning/panda/solutions/``), for :class:`~ms_graspcorrect.baselines.solution_policies.SolutionPolicy` ``p``."""

from __future__ import annotations

import sapien
from mani_skill.examples.motionplanning.base_motionplanner.utils import get_actor_obb

from .common import CLOSED, sp


def grasp(p) -> sapien.Pose:
    env = p.base
    # the solution grasps at the cube's centre (not the obb's surface point)
    return p._top_down_grasp(get_actor_obb(env.cube), center=sp(env.cube.pose).p)


def phases(p) -> list:
    env = p.base
    grasp = p.grasp_pose
    return [
        *p._close_on(grasp),
        p._move("goal", lambda: sapien.Pose(sp(env.goal_site.pose).p, p._tcp().q), CLOSED),
    ]
