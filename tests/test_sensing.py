"""The realistic-sensing model measured on real hand-camera frames: depth noise against the stereo
formula, holes at depth edges, quantisation, mask IoU, the robot left exact, bleeding, seeding."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ms_graspcorrect.baselines import ScriptedExpert
from ms_graspcorrect.cameras import CameraFrame
from ms_graspcorrect.grasp_moment import robot_segmentation_ids, run_to_grasp
from ms_graspcorrect.sensing import (SensingConfig, Sensor, depth_edges, ground_segmentation_ids, noisy_depth,
                                     noisy_segmentation)

REALISTIC = SensingConfig(mode="realistic")
FIELDS = ("rgb", "depth", "segmentation", "intrinsic", "extrinsic", "cam2world_gl")


@pytest.fixture(scope="module")
def scene(state_env):
    """StackCube-v1 seed 1: the clean expert's pre-grasp hand-camera frame (what the hook sees
    first), with the target's, the robot's and the ground's ids."""
    env = state_env("StackCube-v1")
    frame = run_to_grasp(env, ScriptedExpert(env), seed=1).pre_frame
    u = env.unwrapped
    return dict(frame=frame, target=int(u.cubeA.per_scene_id[0]), other=int(u.cubeB.per_scene_id[0]),
                robot=robot_segmentation_ids(env), ground=ground_segmentation_ids(env), names=u.segmentation_id_map)


def sensor(scene, config=REALISTIC, seed=0) -> Sensor:
    s = Sensor(config, scene["robot"], scene["ground"])
    s.reset(seed)
    return s


def test_ground_ids_are_the_table_and_the_ground(scene):
    names = {scene["names"][int(i)].name for i in scene["ground"]}
    assert names == {"table-workspace", "ground"}
    seg = scene["frame"].segmentation[0]
    # the table fills most of the hand camera's view; the target is mid-sized
    assert (np.isin(seg, scene["ground"])).mean() > 0.6 and 400 < (seg == scene["target"]).sum() < 2000
    assert scene["frame"].rgb.shape == (1, 128, 128, 3) and scene["frame"].intrinsic[0, 0, 0] == pytest.approx(64)


def test_depth_error_grows_with_distance_as_the_stereo_formula(scene):
    """Planes at 0.1/0.2/0.4 m with the real camera's focal length: std of (noisy - exact) is
    z^2 * subpixel / (f * B) within 15 % (1 mm quantisation adds ~8 % at 0.1 m); and on the real
    table, flat and facing the camera, away from edges and shadows, the same."""
    k = scene["frame"].intrinsic[0]
    f, c = float(k[0, 0]), REALISTIC
    rgb = np.full((128, 128, 3), 128, np.uint8)
    stds = []
    for i, z in enumerate((0.1, 0.2, 0.4)):
        out = noisy_depth(np.full((128, 128), z, np.float32), rgb, k, c, np.random.default_rng(i))
        assert (out > 0).all()
        stds.append(float((out - z).std()))
        assert stds[-1] == pytest.approx(z**2 * c.subpixel / (f * c.baseline_m), rel=0.15), z
    assert stds[0] < stds[1] < stds[2] and stds[2] > 10 * stds[0]
    frame = scene["frame"]
    seg, depth = frame.segmentation[0], frame.depth[0]
    table = np.isin(seg, scene["ground"]) & ~depth_edges(depth, c.edge_jump_m)[0]
    noisy = sensor(scene).see(frame).depth[0]
    ok = table & (noisy > 0)
    z = float(np.median(depth[table]))
    assert np.ptp(depth[table]) < 0.002 and ok.sum() > 5000  # one flat plane
    assert float((noisy[ok] - depth[ok]).std()) == pytest.approx(z**2 * c.subpixel / (f * c.baseline_m), rel=0.2)


def test_holes_on_the_target_are_few_and_at_its_depth_edges(scene):
    """Over 10 draws: 2-15 % of the target's pixels have no depth, and an edge pixel is far more
    often invalid than an interior one."""
    frame, s = scene["frame"], sensor(scene)
    mask = frame.segmentation[0] == scene["target"]
    edge = depth_edges(frame.depth[0], REALISTIC.edge_jump_m)[0]
    invalid = np.stack([s.see(frame).depth[0] == 0 for _ in range(10)])
    hole = invalid[:, mask].mean()
    at_edge, inside = invalid[:, mask & edge].mean(), invalid[:, mask & ~edge].mean()
    assert 0.02 < hole < 0.15, hole
    assert at_edge > 0.3 and at_edge > 10 * inside + 0.1, (at_edge, inside)


def test_valid_depths_are_multiples_of_the_depth_unit(scene):
    frame = scene["frame"]
    sensed = ~np.isin(frame.segmentation[0], scene["robot"])  # the robot's depth is its model's
    for unit in (0.001, 0.004):
        d = sensor(scene, replace(REALISTIC, depth_unit_m=unit)).see(frame).depth[0]
        q = d[sensed & (d > 0)] / unit
        assert len(q) > 10000 and np.abs(q - np.round(q)).max() < 1e-3, unit
    d = sensor(scene, replace(REALISTIC, depth_unit_m=0.0)).see(frame).depth[0]
    q = d[sensed & (d > 0)] / 0.001
    assert np.abs(q - np.round(q)).max() > 0.1  # no unit: not quantised


def test_stereo_shadow_is_a_band_left_of_a_foreground_edge(scene):
    """A 0.1 m square on a 0.2 m plane: f*B*(1/0.1 - 1/0.2) = 5.76 px -> 5 invalid columns on its
    left, none on its right."""
    k = scene["frame"].intrinsic[0]
    depth = np.full((64, 64), 0.2, np.float32)
    depth[20:40, 30:50] = 0.1
    c = replace(REALISTIC, subpixel=0.0, edge_dropout=0.0)
    out = noisy_depth(depth, np.full((64, 64, 3), 128, np.uint8), k, c, np.random.default_rng(0))
    row = out[30]
    assert (row[25:30] == 0).all() and row[24] > 0 and (row[30:] > 0).all()
    assert (noisy_depth(depth, np.full((64, 64, 3), 128, np.uint8), k, replace(c, shadow=False),
                        np.random.default_rng(0))[30] > 0).all()


def test_target_mask_iou_and_the_robot_left_exact(scene):
    """Over 20 draws the target's mask IoU to the exact one stays in 0.8-0.97 (mean 0.85-0.95);
    robot pixels keep their id and depth, and no mask grows over them; the ground keeps its id
    where no mask grows over it."""
    frame = scene["frame"]
    seg, target = frame.segmentation[0], scene["target"]
    robot = np.isin(seg, scene["robot"])
    s, ious = sensor(scene, replace(REALISTIC, miss_prob=0.0)), []
    for _ in range(20):
        g = s.see(frame)
        out = g.segmentation[0]
        m, m0 = out == target, seg == target
        ious.append((m & m0).sum() / (m | m0).sum())
        assert (out[robot] == seg[robot]).all() and (np.isin(out, scene["robot"]) == robot).all()
        assert (g.depth[0][robot] == frame.depth[0][robot]).all()
        assert np.isin(out[np.isin(seg, scene["ground"])], list(scene["ground"]) + [target, scene["other"]]).all()
    assert 0.85 < np.mean(ious) < 0.95 and min(ious) > 0.8 and max(ious) < 0.97, ious


def test_a_missed_object_is_gone(scene):
    frame = scene["frame"]
    out = sensor(scene, replace(REALISTIC, miss_prob=1.0)).see(frame).segmentation[0]
    assert not np.isin(out, [scene["target"], scene["other"]]).any()
    robot = np.isin(frame.segmentation[0], scene["robot"])
    assert (out[robot] == frame.segmentation[0][robot]).all() and np.isin(out, scene["ground"]).mean() > 0.6


def test_a_mask_bleeds_into_a_touching_object_only():
    """Two touching squares (ids 5, 6) on ground 1, a robot square (2) touching 5: one square
    takes 1-2 columns of the other; the robot is never taken; at a 10 cm depth step no bleed."""
    seg = np.ones((40, 60), np.int32)
    seg[10:30, 10:30], seg[10:30, 30:50], seg[30:38, 10:30] = 5, 6, 2
    c = replace(REALISTIC, boundary_px=0.0, holes=0.0, bleed_prob=1.0, bleed_px=2, miss_prob=0.0)
    flat, widths = np.full(seg.shape, 0.3, np.float32), set()
    for i in range(10):
        out = noisy_segmentation(seg, flat, c, np.random.default_rng(i), keep_ids=(2,), ground_ids=(1,))
        changed = out != seg
        assert (out[seg == 2] == 2).all() and (out[seg == 1] == 1).all()
        cols = np.unique(np.nonzero(changed)[1])
        assert changed.sum() in (20, 40) and set(out[changed]) <= {5, 6}, (i, cols)
        widths.add(len(cols))
    assert widths == {1, 2}
    step = flat.copy()
    step[:, 30:] = 0.4
    out = noisy_segmentation(seg, step, c, np.random.default_rng(0), keep_ids=(2,), ground_ids=(1,))
    assert (out == seg).all()
    assert (noisy_segmentation(seg, flat, replace(c, bleed_prob=0.0), np.random.default_rng(0), (2,), (1,)) == seg).all()


def test_exact_mode_seeding_and_inputs(scene):
    frame = scene["frame"]
    assert Sensor(SensingConfig(), scene["robot"]).see(frame) is frame
    before = {f: getattr(frame, f).copy() for f in FIELDS}
    a, b = sensor(scene, seed=3), sensor(scene, seed=3)
    b.see(frame)
    b.reset(3)  # what ran before the reset does not matter
    fa, fb = a.see(frame), b.see(frame)
    assert (fa.depth == fb.depth).all() and (fa.segmentation == fb.segmentation).all()
    assert fa.depth is not frame.depth and (fa.rgb == frame.rgb).all()
    fc = sensor(scene, seed=4).see(frame)
    assert (fc.depth != fa.depth).mean() > 0.5 and (fc.segmentation != fa.segmentation).any()
    assert (a.see(frame).depth != fa.depth).mean() > 0.5  # the next call draws afresh
    other = sensor(scene, replace(REALISTIC, seed=1), seed=3).see(frame)
    assert (other.depth != fa.depth).mean() > 0.5
    for f, v in before.items():
        assert (getattr(frame, f) == v).all(), f
    two = CameraFrame(*(np.concatenate([getattr(frame, f)] * 2) for f in FIELDS))
    out = sensor(scene).see(two)
    assert out.depth.shape == two.depth.shape and (out.depth[0] != out.depth[1]).mean() > 0.5


def test_a_look_aside_leaves_the_noise_of_later_frames_as_it_was(scene):
    frame = scene["frame"]
    a, b = sensor(scene, seed=3), sensor(scene, seed=3)
    first = a.see(frame)
    assert (b.see(frame).depth == first.depth).all()
    extra = b.see(frame, aside=True)  # an extra look: its own noise, not the main stream's
    assert (extra.depth != first.depth).mean() > 0.5
    assert (b.see(frame, aside=True).depth != extra.depth).mean() > 0.5  # the side stream draws afresh too
    fa, fb = a.see(frame), b.see(frame)
    assert (fa.depth == fb.depth).all() and (fa.segmentation == fb.segmentation).all()


def test_a_look_again_leaves_both_other_streams_as_they_were(scene):
    frame = scene["frame"]
    a, b = sensor(scene, seed=3), sensor(scene, seed=3)
    a.see(frame), b.see(frame)
    again = b.see(frame, again=True)  # the camera's next frame at the grasp moment: a stream of its own
    aside_a, aside_b = a.see(frame, aside=True), b.see(frame, aside=True)
    assert (aside_a.depth == aside_b.depth).all() and (again.depth != aside_b.depth).mean() > 0.5
    assert (b.see(frame, again=True).depth != again.depth).mean() > 0.5
    assert (a.see(frame).depth == b.see(frame).depth).all()


@pytest.mark.parametrize("field, value", [("mode", "noisy"), ("baseline_m", 0.0), ("subpixel", -0.1),
                                          ("edge_dropout", 1.5), ("bleed_px", 1.5), ("seed", -1), ("shadow", "yes"),
                                          ("holes", float("nan")), ("max_depth_m", 0.02), ("dark_below", 0.99)])
def test_bad_configs_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"SensingConfig\.{field}"):
        SensingConfig(**{"mode": "realistic", field: value})


def test_reset_refuses_a_negative_seed():
    with pytest.raises(ValueError, match="seed"):
        Sensor(REALISTIC).reset(-1)
