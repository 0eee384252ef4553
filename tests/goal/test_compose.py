"""Goal composition on real rendered frames, against the real image at the reference grasp."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ms_graspcorrect.baselines import GraspNoise
from ms_graspcorrect.goal import GoalComposer, GoalConfig, fit_similarity, goal_tcp_pose, mask_iou
from ms_graspcorrect.evaluation.goal import compose_case, ground_truth_case, score


@pytest.fixture(scope="module")
def case(state_env):
    return ground_truth_case(state_env("StackBlocks-v1"), "StackBlocks-v1", 1, GraspNoise())


def test_fit_similarity_recovers_a_known_transform():
    rng = np.random.default_rng(0)
    src = rng.uniform(0, 128, (50, 2))
    ang, s, t = 0.3, 1.25, np.array([4.0, -7.0])
    r = s * np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    a = fit_similarity(src, src @ r.T + t)
    np.testing.assert_allclose(a, np.c_[r, t], atol=1e-9)


def test_goal_tcp_puts_the_pads_on_the_contacts():
    tcp = np.eye(4)
    tcp[:3, :3] = np.diag([1.0, -1.0, -1.0])  # pointing down
    tcp[:3, 3] = [0.5, 0.1, 0.2]
    contacts = np.array([[0.4, 0.0, 0.03], [0.42, 0.05, 0.03]])
    pose = goal_tcp_pose(contacts, tcp, (0.0, 0.0, 0.0))
    np.testing.assert_allclose(pose[:3, 2], tcp[:3, 2])  # same approach axis
    np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)
    local = np.linalg.inv(pose) @ np.c_[contacts, np.ones(2)].T
    np.testing.assert_allclose(local[[0, 2]], 0.0, atol=1e-12)  # on the closing axis, at the TCP
    assert local[1, 0] == pytest.approx(-local[1, 1])
    assert pose[:3, 1] @ tcp[:3, 1] > 0  # the smaller of the two turns


@pytest.mark.parametrize("warp", ["depth", "similarity"])
def test_composite_matches_the_real_image_at_the_reference_grasp(case, warp):
    goal = compose_case(case, GoalComposer(GoalConfig(object_warp=warp)))
    assert goal.ok, goal.reason
    s = score(case, goal)
    # The noisy frame shows the block elsewhere; the composite puts it where the real image has it.
    assert s["input_iou"] < 0.7
    assert s["iou"] > 0.8 and s["iou"] > s["input_iou"] + 0.2
    assert s["psnr"] > s["input_psnr"] and s["ssim"] > s["input_ssim"]
    assert goal.rgb.shape == case.noisy.frame.rgb[0].shape and goal.rgb.dtype == np.uint8
    assert set(goal.sources) <= {"t(g)", "t(g)-W"} and goal.sources
    assert goal.seconds["total"] > 0


def test_no_correction_reproduces_the_input(case):
    """Contacts where the noisy pads already are: the goal camera is the t(g) camera."""
    tcp = case.noisy.tcp_world
    half = np.linalg.norm(case.closed_pads[1] - case.closed_pads[0]) / 2
    pads = (tcp @ np.array([[0, half, 0.0005, 1], [0, -half, 0.0005, 1]]).T).T[:, :3]
    goal = compose_case(case, GoalComposer(), contacts=pads)
    assert goal.ok, goal.reason
    np.testing.assert_allclose(goal.goal_extrinsic, case.noisy.frame.extrinsic[0], atol=1e-5)
    obj = case.masks(case.noisy.frame)[0]
    assert mask_iou(goal.object_mask, obj) > 0.9


def test_the_true_background_scores_the_inpainting(case):
    goal = compose_case(case, GoalComposer())
    s = score(case, goal)
    truth = case.true_background.rgb[0]
    # The hidden render shows neither gripper nor block, so it differs from the input there.
    obj, grip = case.masks(case.noisy.frame)
    assert np.abs(truth[obj].astype(int) - case.noisy.frame.rgb[0][obj]).mean() > 20
    assert s["inpaint_psnr"] > 15


def test_saves_every_stage(case, tmp_path):
    goal = compose_case(case, GoalComposer())
    folder = goal.save(tmp_path / "goal")
    assert {p.name for p in folder.iterdir()} == {"background.png", "cutout.png", "composite.png", "goal.json"}


def _compose(case, **over):
    obj, grip = case.masks(case.noisy.frame)
    args = dict(frame=case.noisy.frame, contacts=case.contacts, tcp_world=case.noisy.tcp_world, object_mask=obj,
                gripper_mask=grip, pre_frame=case.noisy.pre_frame, pre_object_mask=case.masks(case.noisy.pre_frame)[0])
    args.update(over)
    return GoalComposer().compose(**args)


def test_inputs_that_cannot_make_a_goal_say_why(case):
    empty = np.zeros_like(case.masks(case.noisy.frame)[0])
    g = _compose(case, object_mask=empty, pre_object_mask=empty)
    assert not g.ok and "fewer than" in g.reason and g.rgb is None
    far = case.contacts + np.array([0.0, 0.0, 1.0])
    g = _compose(case, contacts=far)
    assert not g.ok and "outside every frame" in g.reason
    g = _compose(case, contacts=case.contacts + np.array([0.0, 0.0, 0.045]))  # in view, above the block
    assert not g.ok and "from the object" in g.reason
    g = _compose(case, contacts=np.full((2, 3), np.nan))
    assert not g.ok and "finite" in g.reason
    same = np.repeat(case.contacts[:1], 2, 0)
    g = _compose(case, contacts=same)
    assert not g.ok and "coincide" in g.reason
    everything = np.ones_like(empty)
    g = _compose(case, gripper_mask=everything)
    assert not g.ok and "whole frame" in g.reason


def test_malformed_inputs_raise_before_opencv(case):
    with pytest.raises(ValueError, match="contacts must be"):
        _compose(case, contacts=np.zeros(3))
    with pytest.raises(ValueError, match="object_mask"):
        _compose(case, object_mask=np.zeros((64, 64), bool))
    with pytest.raises(ValueError, match="tcp_world"):
        _compose(case, tcp_world=np.eye(3))
    small = dataclasses.replace(case.noisy.frame, depth=case.noisy.frame.depth[:, :64])
    with pytest.raises(ValueError, match="depth"):
        _compose(case, frame=small)
    two = dataclasses.replace(case.noisy.frame, rgb=np.repeat(case.noisy.frame.rgb, 2, 0))
    with pytest.raises(ValueError, match="one env at a time"):
        _compose(case, frame=two)
    with pytest.raises(ValueError, match="pre_object_mask"):
        _compose(case, pre_object_mask=None)
    with pytest.raises(ValueError, match="object_warp"):
        GoalConfig(object_warp="flow")
