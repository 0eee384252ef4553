"""Where a correction lands on a peg and a charger, on the hand camera's real rendered views.

A policy after ManiSkill's motion-planning solutions (``baselines.solution_policies``) grasps with
the issue's noise (1.5 cm in x and y, 15 deg in yaw), approaching as the solution does or with its
hand turned half a turn (the camera then sees the object's other end). At the grasp moment the
hook's perception (o_t(g)-W and the earlier frames :mod:`~ms_graspcorrect.correction.wide_view`
renders) and its choice run on that grasp moved to 5 cm from the reference toward the object's
head (outside the prior); the
prior is fitted from the package's clean expert, which grasps at the task's reference grasp. The
corrected grasp must lie within 1 cm of the reference grasp (the simulator's, read for the check
only) where the views see both ends of the object, and within 3.5 cm where they see one (the grasp is
then placed the demonstrations' distance from that end, and pegs differ in length; seen from its
head alone, a peg's grasp 5 cm off lies where a shorter peg's would, and may be kept). Where no view shows the part of the object the reference lies on (a turned hand near the
peg's head), no grasp there can be checked and the choice keeps the policy's: allowed, and counted.
Before this round a peg's correction landed 57-71 mm from the policy's grasp."""

from __future__ import annotations

import numpy as np
import pytest
import sapien

from ms_graspcorrect.baselines.solution_policies import SolutionPolicy
from ms_graspcorrect.tasks.stock import grasp_spec, target_segmentation_id
from ms_graspcorrect.cameras import capture
from ms_graspcorrect.baselines.policy_recordings import record_demonstrations
from ms_graspcorrect.correction.trajectory_grasps import trajectory_grasps
from ms_graspcorrect.correction.grasp_choice import choose_grasp
from ms_graspcorrect.correction.grasp_prior import fit_prior
from ms_graspcorrect.correction.stability import ObjectModel
from ms_graspcorrect.correction.wide_view import look_back
from ms_graspcorrect.detection.geometry import ObjectView
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.grasp_moment import HAND_CAMERA, robot_segmentation_ids

W = 10


def _grasp_moment(env, policy, seed: int, turned: bool):
    """Run ``policy`` to its grasp moment; the states on the way, the TCP and the jaws' half span there."""
    u = env.unwrapped
    env.reset(seed=seed)
    policy.reset(seed)
    if turned:  # the same grasp, the hand turned half a turn about the approach
        policy.grasp_pose = policy.grasp_pose * sapien.Pose(q=[0.0, 0.0, 0.0, 1.0])
        from ms_graspcorrect.baselines.solutions import TASKS

        policy._plan = type(policy._plan)(phases=TASKS[policy.task].phases(policy))
    states = []
    for _ in range(200):
        a = policy.act(None)
        states.append(u.get_state_dict())
        if a[0, -1] < 0:
            break
        env.step(a)
    tcp = u.agent.tcp.pose.to_transformation_matrix()[0].numpy().astype(np.float64)
    return states, tcp, float(u.agent.robot.get_qpos()[0, -2:].mean())


@pytest.mark.slow
# Seeds whose turned grasp the arm reaches (on others the policy's own plan fails: it is skipped).
@pytest.mark.parametrize("task, seeds", [("PegInsertionSide-v1", (9101, 9105, 9108, 9109)),
                                         ("PlugCharger-v1", (9100, 9101, 9102, 9103))])
def test_a_correction_lands_on_the_reference_grasp_from_either_side(task, seeds, tmp_path):
    env = make_env(task, max_episode_steps=300)
    u = env.unwrapped
    # The expert grasps at the reference grasp whatever happens after: every episode is a sample.
    h5 = record_demonstrations(task, "expert-clean", range(100000, 100008), tmp_path, only_success=False, progress=False)
    prior = fit_prior([(m, tcp, info["frame"]) for m, tcp, info in trajectory_grasps(h5, env)], task)
    policy = SolutionPolicy(env, 0.015, 15.0, noise_seed=3)
    robot = robot_segmentation_ids(env)
    errors, sides, whole = [], set(), []
    for seed in seeds:
        for turned in (False, True):
            states, tcp, half_span = _grasp_moment(env, policy, seed, turned)
            if policy.failed or tcp[2, 3] > 0.08:  # the turned grasp was out of the arm's reach
                continue
            reference = grasp_spec(u).reference_grasp().to_transformation_matrix()[0].numpy()
            sid = int(target_segmentation_id(u)[0])

            def render(k: int):
                i = len(states) - 1 - W - k
                if i < 0:
                    return None
                u.set_state_dict(states[i])
                return capture(env, [HAND_CAMERA])[HAND_CAMERA][0]

            pre = render(0)
            view = ObjectView.from_frame(pre, pre.segmentation[0] == sid)
            model = ObjectModel.before_grasp(view, pre.segmentation[0], robot, tcp)
            frame, _ = look_back(render, sid, robot, tcp, model)
            # The policy's grasp (its turn, its height) moved to 5 cm from the reference toward the
            # object's head (the peg's coloured end, the charger's pins): outside the prior.
            head = grasp_spec(u).target_actor.pose.to_transformation_matrix()[0].numpy()[:2, 0]
            pushed = tcp.copy()
            pushed[:2, 3] = reference[:2, 3] + 0.05 * head / np.linalg.norm(head)
            choice = choose_grasp(model, pushed, half_span, prior, frame=frame)
            if frame.whole:  # the views place the grasp along the object: it must be corrected
                assert not choice.keep or choice.reason.startswith("no-stable-grasp-found"), (seed, turned, choice.reason)
            if not choice.keep:  # else no grasp the views can check lies there, or (one end seen) the
                # distance from that end admits it for an object of another length: the policy's goes ahead
                errors.append(float(np.linalg.norm(choice.pose[:2, 3] - reference[:2, 3])))
                sides.add(turned)
                whole.append(frame.whole)
    env.close()
    assert len(errors) >= 4 and sides == {False, True} and whole.count(True) >= 3
    errors, whole = np.array(errors), np.array(whole)
    assert errors[whole].max() <= 0.01, np.round(errors * 1000, 1)
    # Seen from one end only, the grasp is placed the demonstrations' distance from that end: off by
    # the pegs' spread in length (half-lengths 8.5-12.5 cm; the reference lies half a half-length
    # from the tail, one and a half from the head: up to 3 cm apart for two pegs, seen from the head).
    assert len(errors[~whole]) == 0 or errors[~whole].max() <= 0.035, np.round(errors * 1000, 1)
