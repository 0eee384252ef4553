"""PegInsertionSide-v1: the grasp and the phases of ManiSkill's motion-planning solution
(``mani_skill/examples/motionplanning/panda/solutions/``), for :class:`~ms_graspcorrect.baselines.solution_policies.SolutionPolicy` ``p``."""

from __future__ import annotations

import sapien
from mani_skill.examples.motionplanning.base_motionplanner.utils import get_actor_obb

from .common import CLOSED, sp


def grasp(p) -> sapien.Pose:
    env = p.base
    grasp_pose = p._top_down_grasp(get_actor_obb(env.peg))
    half_length = env.peg_half_sizes[0, 0].item()
    return grasp_pose * sapien.Pose([-max(0.05, half_length / 2 + 0.01), 0, 0])


def phases(p) -> list:
    env = p.base
    grasp = p.grasp_pose
    half_length = env.peg_half_sizes[0, 0].item()
    offset = sapien.Pose([-0.01 - half_length, 0, 0])
    state = {}

    def pre_insert():
        # align the peg with the hole, from the peg's pose in the hand as it is now
        goal = sp(env.goal_pose)
        state["insert"] = goal * sp(env.peg.pose).inv() * p._tcp()
        state["pre_insert"] = state["insert"] * offset
        return state["pre_insert"]

    def refine():
        # the solution's correction: where the peg should be / where it is
        delta = sp(env.goal_pose) * offset * sp(env.peg.pose).inv()
        state["pre_insert"] = delta * state["pre_insert"]
        return state["pre_insert"]

    def insert():
        # the solution's final push, insert_pose * Pose([0.05, 0, 0]): the peg 5 cm past the
        # goal.  Taken from the refined pre-insert pose and along the peg's (= the hole's)
        # axis: the TCP moves by  goal * [0.05, 0, 0] * (goal * offset)^-1  (see module doc)
        goal = sp(env.goal_pose)
        return goal * sapien.Pose([0.05, 0, 0]) * (goal * offset).inv() * state["pre_insert"]

    return [
        *p._close_on(grasp),
        p._move("pre_insert", pre_insert, CLOSED),
        *[p._move(f"refine{i}", refine, CLOSED) for i in range(3)],
        p._move("insert", insert, CLOSED),
    ]
