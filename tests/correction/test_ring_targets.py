"""Where a correction puts a square ring's re-grasp (InsertPeg-v2: the hole clears the spoke by
1.8 mm a side, so the ring must sit in the hand within about 2 mm of where the policy believes).

Three faults moved InsertPeg-v2's re-grasps 2-42 mm from the task's grasp (13 of 20 development
episodes failed): the prior aimed where the expert's hand was at its grasp moment, 10-15 mm short
of where its grasp closed; an unsigned offset's median aimed 1.8 mm to one side of the wall's
middle; a target on the far wall put the ring's centre on the other side of the hand; and a
ring's outline with a finger over it was read as a cross, its axes 31 deg from its sides. A
fourth, under realistic sensing: a policy's grasp near the ring's middle is on neither wall's side,
and the target went to the far wall on some noisy frames (the prior's ``side``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_graspcorrect.baselines.policies import load_policy
from ms_graspcorrect.tasks.stock import grasp_spec
from ms_graspcorrect.correction import GraspCorrect
from ms_graspcorrect.baselines.policy_recordings import record_demonstrations
from ms_graspcorrect.correction.trajectory_grasps import trajectory_grasps
from ms_graspcorrect.correction.grasp_prior import fit_prior, folded_centre
from ms_graspcorrect.correction.labelled_attempts import demonstration
from ms_graspcorrect.correction.object_frame import outline_solidity
from ms_graspcorrect.correction.stability import ObjectModel
from ms_graspcorrect.envs import episode_steps, make_env
from ms_graspcorrect.evaluation.with_without import condition_config

from .synthetic_view import box_view, top_down_tcp

TASK = "InsertPeg-v2"
WALL = (0.0275 + 0.0143) / 2  # the ring's wall middle, from its centre (tasks/insert_peg_v2.py)


def test_folded_centre_finds_where_absolute_offsets_come_from():
    rng = np.random.default_rng(0)
    at_zero = np.abs(rng.normal(0.0, 0.002, 400))
    assert np.median(at_zero) > 0.001  # what the median said
    assert folded_centre(at_zero) == 0.0
    for seed in range(20):  # 30 samples, as a prior is fitted from
        assert folded_centre(np.abs(np.random.default_rng(seed).normal(0.0, 0.002, 30))) == 0.0
    assert folded_centre(np.abs(rng.normal(0.02, 0.002, 400))) == pytest.approx(0.02, abs=0.0005)
    assert folded_centre(np.zeros(5)) == 0.0


def test_outline_solidity_tells_a_cross_from_a_ring():
    ring = ObjectModel.from_view(box_view(0.055, 0.055, 0.02, yaw_deg=20.0, hole=0.0286))
    cross = ObjectModel.from_view(box_view(0.041, 0.014, 0.03, yaw_deg=20.0, cross=True))
    assert outline_solidity(ring.points[:, :2]) > 0.9  # its hole is inside its outline
    assert outline_solidity(cross.points[:, :2]) < 0.8


def _ring_in(tcp: np.ndarray, ring: np.ndarray) -> tuple[np.ndarray, float]:
    """The ring's centre in the hand's frame (mm) and its yaw there (deg, modulo its 90 deg symmetry)."""
    rel = np.linalg.inv(tcp) @ ring
    return rel[:3, 3] * 1000, float(np.degrees(np.arctan2(rel[1, 0], rel[0, 0])))


def test_demonstrations_say_where_the_grasp_closed(tmp_path):
    """InsertPeg-v2's expert closes its jaws 10-15 mm short of its grasp; the prior's aim is where
    they closed: on the wall's middle."""
    env = make_env(TASK, max_episode_steps=episode_steps(TASK))
    seeds = range(100000, 100003)
    h5 = record_demonstrations(TASK, "expert-clean", seeds, tmp_path, only_success=False, progress=False)
    grasps = trajectory_grasps(h5, env)
    assert len(grasps) == 3
    for m, tcp, info in grasps:
        env.reset(seed=100000 + info["episode_id"])
        ring = env.unwrapped.ring.pose.to_transformation_matrix()[0].numpy().astype(np.float64)
        at_close, _ = _ring_in(info["closed_tcp"], ring)
        assert abs(abs(at_close[1]) - 1000 * WALL) < 1.5 and abs(at_close[0]) < 1.5
    prior = fit_prior([demonstration(g) for g in grasps], TASK)
    assert prior.closes["along"] * 0.0275 == pytest.approx(WALL, abs=0.0015)
    assert prior.target_window()["along"] <= 0.1
    # ... on the wall facing the robot (its base at the world's yaw): the side it closed on.
    assert abs((prior.closes["side"] + 360) % 360 - 180) <= 45 and prior.target_window()["side"] < 90
    env.close()


@pytest.mark.parametrize("seed", [5, 9])
def test_a_ring_re_grasp_lands_where_the_policy_believes_it_holds_the_ring(seed):
    """Seed 5: the target went to the far wall (the ring's centre 39 mm to the other side); seed
    9: the frame's axes 31 deg from the ring's sides. The corrected grasp must hold the ring where
    the reference grasp would (within 2.5 mm and 5 deg, on the ring as it lies at the second look)."""
    env = make_env(TASK, max_episode_steps=episode_steps(TASK))
    u = env.unwrapped
    cfg = condition_config("with")
    hook = GraspCorrect(env, cfg)
    policy = load_policy("expert", hook, TASK)
    seen = {}
    look = hook._look_again

    def watch(b):
        look(b)
        ring = u.ring.pose.to_transformation_matrix()[0].numpy().astype(np.float64)
        ref = grasp_spec(u).reference_grasp().to_transformation_matrix()[0].numpy().astype(np.float64)
        seen["target"] = _ring_in(np.array(hook._active[b].corrected_tcp), ring)
        seen["reference"] = _ring_in(ref, ring)

    hook._look_again = watch
    obs, _ = hook.reset(seed=seed, options=dict(reconfigure=True))
    policy.reset(seed)
    for _ in range(90):
        if "target" in seen:
            break
        obs, *_ = hook.step(policy.act(obs) if not hook.correcting.any() else torch.zeros(1, 8))
    assert "target" in seen, "the hook did not re-grasp"
    (p, yaw), (p_ref, yaw_ref) = seen["target"], seen["reference"]
    assert np.linalg.norm(p[:2] - p_ref[:2]) < 2.5
    assert abs((yaw - yaw_ref + 45) % 90 - 45) < 5.0
    hook.close()


def test_a_prior_with_end_distances_checks_a_target_on_a_one_end_view():
    """A prior with ``ends`` (a peg's distances from its seen end) and a target window: the check
    on a view that sees one end ran into the loop variable that shadowed the window's helper
    (every PegInsertionSide-v1 correction ended in ``TypeError`` for a while)."""
    from ms_graspcorrect.correction.grasp_prior import GraspPrior
    from ms_graspcorrect.correction.object_frame import ObjectFrame

    prior = GraspPrior(task="peg", yaw=(90.0, 30.0), yaw_period=180.0, across=(0.6, 0.3), along=(0.0, 1.0), signed=True,
                       samples=10, ends={"dark": (0.05, 0.015)}, closes={"along": 0.5, "window": {"along": 0.05}})
    frame = ObjectFrame(np.zeros(2), np.array([1.0, 0.0]), np.array([0.2, 0.02]), 180.0, True, ends=(True, False),
                        span=(-0.1, 0.05))
    feats = dict(yaw=np.array([90.0, 40.0]), across=np.array([0.6, 0.6]), along=np.array([0.0, 0.0]),
                 from_dark=np.array([0.05, 0.05]), from_bright=np.array([np.nan, np.nan]))
    ok = prior.accepts(feats, frame, complete=False, scale=0.15, aim=prior.target_aim(), window=prior.target_window())
    assert ok.tolist() == [True, False]  # the second is turned 50 deg from the prior's yaw


@pytest.mark.parametrize("base_yaw", [0.0, np.pi])
def test_a_ring_correction_goes_to_the_wall_the_task_grasps(base_yaw):
    """InsertPeg-v2's expert grasps the wall facing the robot (the prior's ``side``, 176 deg from
    the base's x axis). A policy's grasp near the ring's middle, a jaw on the far wall, is on
    neither wall's side: the correction went to the far wall on some noisy frames and held the ring
    mirrored in the hand (its centre 42 mm from where the policy believed). It goes to the wall
    facing the robot, wherever the robot's base faces; without the prior's side, to the pose's side."""
    from dataclasses import replace

    from ms_graspcorrect.correction.grasp_choice import choose_grasp
    from ms_graspcorrect.correction.grasp_prior import packaged_prior

    ring = ObjectModel.from_view(box_view(0.055, 0.055, 0.02, hole=0.0286))
    prior = packaged_prior(TASK)
    assert prior.closes["side"] == pytest.approx(180.0, abs=10.0) and prior.target_window()["side"] < 90.0
    rot = np.array([[np.cos(base_yaw), -np.sin(base_yaw)], [np.sin(base_yaw), np.cos(base_yaw)]])
    x, y = rot @ np.array([0.005, 0.0])  # 5 mm from the middle, away from the robot
    policy = top_down_tcp(x, y, 0.012, np.degrees(base_yaw))
    choice = choose_grasp(ring, policy, half_span=0.0225, prior=prior, base_yaw=base_yaw)
    assert not choice.keep, choice.reason
    on_wall = float((rot.T @ choice.pose[:2, 3])[0])  # along the base's x axis: toward the robot is -
    assert on_wall == pytest.approx(-WALL, abs=0.003), choice.chosen
    closes = {k: v for k, v in prior.closes.items() if k != "side"}
    closes["window"] = {k: v for k, v in prior.closes["window"].items() if k != "side"}
    blind = choose_grasp(ring, policy, half_span=0.0225, prior=replace(prior, closes=closes), base_yaw=base_yaw)
    assert float((rot.T @ blind.pose[:2, 3])[0]) == pytest.approx(WALL, abs=0.003), blind.chosen


def test_the_side_is_fitted_only_where_the_demonstrations_agree_on_it():
    """Grasps closed on the -x wall of a ring give the side 180 deg and a window under 90; half
    of them on the +x wall give none (the demonstrations say nothing of which wall); a robot base
    turned 90 deg turns the bearing with it."""
    ring = ObjectModel.from_view(box_view(0.055, 0.055, 0.02, hole=0.0286))
    near = [top_down_tcp(-WALL + dx, dy, 0.012, 0.0) for dx, dy in zip(np.linspace(-0.001, 0.001, 8), np.linspace(-0.002, 0.002, 8))]
    far = [top_down_tcp(WALL + dx, dy, 0.012, 0.0) for dx, dy in zip(np.linspace(-0.001, 0.001, 8), np.linspace(-0.002, 0.002, 8))]
    one = fit_prior([(ring, t, None, t, 0.0) for t in near], TASK)
    assert one.closes["side"] == pytest.approx(180.0, abs=1.0) or one.closes["side"] == pytest.approx(-180.0, abs=1.0)
    assert one.target_window()["side"] < 90.0
    both = fit_prior([(ring, t, None, t, 0.0) for t in near + far], TASK)
    assert "side" not in both.closes and "side" not in both.target_window()
    turned = fit_prior([(ring, t, None, t, np.pi / 2) for t in near], TASK)
    assert turned.closes["side"] == pytest.approx(90.0, abs=1.0)  # 180 in the world, 90 from a base facing +y
