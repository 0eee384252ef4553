"""The hook under realistic sensing: frames repaired, a measured confidence in every record, the
policy's grasp kept when perception is too poor, exact sensing untouched, noise paired by seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.cameras import CameraFrame
from ms_graspcorrect.correction import CorrectionConfig, GraspCorrect
from ms_graspcorrect.correction.grasp_prior import MAX_SIZE_SCALE, packaged_prior
from ms_graspcorrect.perception_repair import PerceptionConfig, repair_frame, target_confidence
from ms_graspcorrect.sensing import SensingConfig

REALISTIC = SensingConfig(mode="realistic")
NOISE = GraspNoise()  # the package's default noisy expert


def _frame(depth, seg):
    n = depth.shape[0]
    return CameraFrame(np.zeros((1, n, n, 3), np.uint8), depth[None].astype(np.float32), seg[None].astype(np.int32),
                       np.eye(3, dtype=np.float32)[None], np.zeros((1, 3, 4), np.float32), np.eye(4, dtype=np.float32)[None])


def test_repair_fills_holes_on_the_surface_and_drops_outliers_from_the_mask():
    n = 24
    depth = np.full((n, n), 0.50)  # the table
    seg = np.full((n, n), 1)  # ground id 1
    seg[6:18, 6:18] = 7  # an object on a 0.40 m plane
    depth[6:18, 6:18] = 0.40
    seg[0:4, 0:4] = 3  # a robot link
    depth[0:4, 0:4] = 0.2
    depth[10:12, 10:12] = 0.0  # a hole in the object
    depth[14, 9] = 0.46  # a flying pixel inside the object
    depth[1, 1] = 0.0  # the robot keeps its own hole
    frame = _frame(depth, seg)
    before = (frame.depth.copy(), frame.segmentation.copy())
    out = repair_frame(frame, keep_ids=(3,), config=PerceptionConfig(), ground_ids=(1,))
    assert np.array_equal(frame.depth, before[0]) and np.array_equal(frame.segmentation, before[1])  # input untouched
    assert np.allclose(out.depth[0, 10:12, 10:12], 0.40)  # filled on the object's surface
    assert out.segmentation[0, 14, 9] == 0 and out.outliers[0, 14, 9]  # the outlier left the mask
    assert out.depth[0, 1, 1] == 0.0 and (out.segmentation[0, 0:4, 0:4] == 3).all()  # the robot as it was
    assert (out.segmentation[0] == 1).sum() == (seg == 1).sum()  # the ground is not an object
    conf = target_confidence(out, 7)
    assert conf["pixels"] == 144 and conf["measured"] == pytest.approx(1 - 4 / 144, abs=1e-3)
    assert conf["valid"] == 1.0  # the hole filled: the hook has depth for all of it
    assert conf["inliers"] == pytest.approx(1 - 1 / 144, abs=1e-3)  # the flying pixel
    assert conf["confidence"] == pytest.approx(conf["valid"] * conf["inliers"], abs=1e-3)
    assert target_confidence(out, 99)["confidence"] == 0.0  # not seen at all


def test_masks_are_cleared_to_the_depth_edge_and_closed_on_the_surface_but_never_grown():
    n = 40
    depth, exact = np.full((n, n), 0.50), np.full((n, n), 1)  # the table, ground id 1
    exact[10:30, 10:30], depth[10:30, 10:30] = 7, 0.42  # an object standing 8 cm out of the table
    exact[10:30, 30:36], depth[10:30, 30:36] = 8, 0.42  # a touching object at its depth
    exact[22:25, 22:25], depth[22:25, 22:25] = 1, 0.50  # a hole through the object: the table shows
    seg = exact.copy()
    seg[10:30, 10:12] = 1  # the segmenter missed the object's left two columns
    seg[8:10, 14:26] = 7  # bled two rows onto the table above it
    seg[10:30, 30] = 7  # and one column into the touching object
    seg[17:19, 17:19] = 0  # and left a 4 px hole on its surface
    depth[29, 14:20] = 0.46  # flying pixels along its lower edge, between the object and the table
    depth[28, 22:24] = 0.0  # and an edge dropout
    out = repair_frame(_frame(depth, seg), config=PerceptionConfig(), ground_ids=(1,)).segmentation[0]
    assert (out[8:10, 14:26] != 7).all() and (out[29, 14:20] != 7).all()  # bled and flying pixels out
    assert (out[28, 22:24] != 7).all()  # a boundary pixel without depth is not filled from the object's
    assert (out[17:19, 17:19] == 7).all()  # the small hole on the surface closed
    assert (out[22:25, 22:25] != 7).all()  # the hole through the object stays open
    assert (out[10:30, 10:12] != 7).all()  # never grown by depth: what the segmenter missed stays missed
    assert (out[10:30, 30] == 7).all()  # the same depth: the touching object's pixels stay where the segmenter put them
    assert (out[10:30, 31:36] == 8).all()
    assert (out[12:27, 13:28][exact[12:27, 13:28] == 7] == 7).all()  # the object's inside is kept


def test_a_steep_wall_and_a_thin_rim_beside_a_deep_inside_keep_their_outline():
    n = 40
    depth, seg = np.full((n, n), 0.60), np.zeros((n, n), int)
    # A cup's side seen obliquely: depth rises 4 mm a pixel towards its outline (rows 10..29).
    seg[10:30, 5:15] = 5
    depth[10:30, 5:15] = (0.40 + 0.004 * np.arange(20))[:, None]
    # A mug's rim, 2 px thick (rows 10-11), its inner wall falling away 2 mm a pixel below it and
    # the deep inside 6 cm below the rim (columns 22-37).
    seg[10:30, 22:38] = 6
    depth[10:30, 22:38] = np.r_[[0.36, 0.36], 0.36 + 0.002 * np.arange(1, 9), np.full(10, 0.42)][:, None]
    depth[29, 8] = 0.52  # a flying pixel on the side's outline, halfway to the table
    out = repair_frame(_frame(depth, seg), config=PerceptionConfig()).segmentation[0]
    side, rim = (seg == 5), (seg == 6)
    side[29, 8] = False
    assert (out[side] == 5).all() and out[29, 8] == 0  # the wall kept, the flying pixel out
    assert (out[rim] == 6).all()  # the rim kept beside the deep inside
    # The first version judged the band against the core's mean depth: it cleared both.
    first = repair_frame(_frame(depth, seg), config=PerceptionConfig(band_test="mean")).segmentation[0]
    assert (first[27:30][side[27:30]] != 5).any() and (first[10:12][rim[10:12]] != 6).any()


def test_a_flying_edge_inside_the_core_does_not_widen_the_surfaces_depth_range():
    """The segmenter bled two columns onto the table, so the band's core reaches the object's own
    edge column, whose depth flies (a stereo camera's mixed pixels, halfway to the table). Taken
    into the core's depth range, that column kept the bled flying column beside it, and then
    itself (its neighbours' median flew too): a peg read 23 mm too wide (PegInsertionSide-v1 seed
    2005). The range comes from the core's pixels that are not jumps."""
    n = 40
    depth, seg = np.full((n, n), 0.50), np.full((n, n), 1)
    seg[10:30, 10:30], depth[10:30, 10:30] = 7, 0.42
    depth[10:30, 29] = 0.46  # the object's edge column flies
    seg[10:30, 30:32] = 7  # bled onto the table
    depth[10:30, 30] = 0.455  # flying too
    out = repair_frame(_frame(depth, seg), config=PerceptionConfig(), ground_ids=(1,)).segmentation[0]
    assert (out[10:30, 29:32] != 7).all()  # both flying columns and the table out
    assert (out[10:30, 12:29] == 7).all()  # the object's surface kept


def test_a_repaired_view_cut_off_by_a_finger_is_not_whole():
    from ms_graspcorrect.correction.stability import ObjectModel
    from ms_graspcorrect.detection.geometry import ObjectView

    n = 40
    f = 60.0
    depth, seg = np.full((n, n), 0.50), np.zeros((n, n), int)
    seg[10:30, 8:30], depth[10:30, 8:30] = 5, 0.40  # the object
    seg[10:30, 30:36], depth[10:30, 30:36] = 9, 0.30  # a finger in front of its right side
    frame = _frame(depth, seg)
    frame.intrinsic[0] = np.array([[f, 0, n / 2], [0, f, n / 2], [0, 0, 1]], np.float32)
    frame.extrinsic[0] = np.array([[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 0.5]], np.float32)
    model = lambda fr, m: ObjectModel.from_view(ObjectView.from_frame(fr, m), occluder=fr.segmentation[0] == 9,  # noqa: E731
                                                layer_z=-1.0)
    assert not model(frame, seg == 5).complete  # exact: the mask meets the finger
    seen = repair_frame(frame, keep_ids=(9,), config=PerceptionConfig())
    cleared = seen.segmentation[0] == 5
    cleared[:, 27:30] = False  # the repair (a shadow, flying pixels) took the columns beside the finger
    assert not model(seen, cleared).complete  # the segmenter's mask still met it
    exact_cleared = _frame(depth, np.where(cleared | (seg != 5), seg, 0))
    exact_cleared.intrinsic[:], exact_cleared.extrinsic[:] = frame.intrinsic, frame.extrinsic
    assert model(exact_cleared, exact_cleared.segmentation[0] == 5).complete  # what the old rule saw: a whole object


def test_a_hole_too_deep_to_fill_leaves_the_mask():
    n = 30
    depth, seg = np.full((n, n), 0.5), np.zeros((n, n), int)
    seg[2:28, 2:28], depth[2:28, 2:28] = 5, 0.4
    depth[5:25, 5:25] = 0.0  # a 20 px hole: 10 px deep from its rim
    out = repair_frame(_frame(depth, seg), config=PerceptionConfig(fill_iterations=3))
    inner = out.segmentation[0, 12:18, 12:18]
    assert (inner == 0).all() and (out.depth[0, 12:18, 12:18] == 0).all()
    assert (out.depth[0][out.segmentation[0] == 5] > 0).all()  # every pixel left in the mask has depth


def test_perception_config_checks_its_fields():
    for bad in (dict(repair="sometimes"), dict(band_test="median"), dict(jump_m=0.0), dict(hole_px=-1), dict(fill_iterations=-1), dict(min_confidence=1.5)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            PerceptionConfig(**bad)
    assert not PerceptionConfig().active("exact") and PerceptionConfig().active("realistic")
    assert PerceptionConfig(repair="always").active("exact") and not PerceptionConfig(repair="never").active("realistic")


def _episode(env, config, seed, extra=20):
    hooked = GraspCorrect(env, config)
    expert = ScriptedExpert(env, noise=NOISE)
    hooked.reset(seed=seed)
    expert.reset(seed)
    records = []
    for _ in range(expert.horizon + extra):
        _, _, _, _, info = hooked.step(expert.act())
        records += [r for r in info.get("graspcorrect", []) if r["outcome"] != "pending"]
    hooked.release()
    return records


def test_the_hook_under_realistic_sensing_records_its_confidence_and_pairs_its_noise(state_env):
    env = state_env("StackBlocks-v1")
    exact = _episode(env, CorrectionConfig(compose_goal=False), seed=3)
    real = _episode(env, CorrectionConfig(compose_goal=False, sensing=REALISTIC), seed=3)
    again = _episode(env, CorrectionConfig(compose_goal=False, sensing=REALISTIC), seed=3)
    assert exact and real
    assert all(r["perception"] is None for r in exact)  # exact frames: nothing repaired, nothing measured
    p = real[0]["perception"]
    assert 0.0 < p["confidence"] <= 1.0 and p["pixels"] > 0 and p["trusted"] == (p["confidence"] >= 0.6)
    assert 1 <= p["trigger_looks"] <= 1 + PerceptionConfig().retries  # frames the grasp moment took (HookEyes.between_jaws)
    assert again[0]["perception"] == p  # the same episode seed, the same noise
    # The policy's grasp is judged at the block's known size where the noisy outline is smaller
    # (GraspPrior.sized); exact sensing never rescales.
    assert all(r["policy_grasp"]["object"]["size_scale"] == 1.0 for r in exact if r["policy_grasp"])
    known = packaged_prior("StackBlocks-v1").sizes[real[0]["target"]]
    for r in (r for r in real if r["policy_grasp"]):
        ob = r["policy_grasp"]["object"]
        ratio = known / math.sqrt(ob["extents_mm"][0] * ob["extents_mm"][1])
        whole = ob["whole_frame"] or ob["rim_fit"]
        want = ratio if whole and 1.0 < ratio <= MAX_SIZE_SCALE else 1.0
        assert ob["size_scale"] == pytest.approx(want, rel=0.01), (ob, known)



def test_too_poor_perception_keeps_the_policys_grasp(state_env):
    env = state_env("StackBlocks-v1")
    strict = CorrectionConfig(compose_goal=False, sensing=REALISTIC, perception=PerceptionConfig(min_confidence=1.0))
    records = _episode(env, strict, seed=3)
    r = records[0]
    assert r["outcome"] == "kept-policy-grasp" and r["reason"].startswith("perception-uncertain")
    assert r["corrected_tcp"] is None and not r["perception"]["trusted"]


def test_a_second_view_that_keeps_the_grasp_is_recorded_and_decides_only_when_asked(state_env):
    from types import SimpleNamespace

    from ms_graspcorrect.correction.seeing import HookEyes

    env = state_env("StackBlocks-v1")
    hooked = GraspCorrect(env, CorrectionConfig(compose_goal=False, sensing=REALISTIC))
    expert = ScriptedExpert(env, noise=NOISE)
    hooked.reset(seed=3)
    expert.reset(3)
    for _ in range(4):  # a few snapshots to look back through
        hooked.step(expert.act())
    seen = []

    def keeping(frame):  # the gate on the second view: it keeps the policy's grasp
        seen.append(frame)
        return "kept"

    def ask(perception, gate):
        eyes = HookEyes(REALISTIC, perception)
        eyes.reset(env, 3, 0)
        rec = SimpleNamespace(pre_frame_steps=1, perception={}, reason="policy grasp too-shallow")
        return eyes.second_view_keeps(env, hooked.snapshots, hooked.twin, 0, False, rec, gate), rec

    decided, rec = ask(PerceptionConfig(), keeping)  # the default: recorded, the correction goes ahead
    assert not decided and rec.perception["second_view"] == "keeps" and rec.reason == "policy grasp too-shallow"
    assert isinstance(seen[-1], CameraFrame) and seen[-1].measured is not None  # rendered, seen, repaired
    decided, rec = ask(PerceptionConfig(second_view="keep"), keeping)
    assert decided and rec.reason.startswith("perception-uncertain: a second view keeps")
    decided, rec = ask(PerceptionConfig(second_view="keep"), lambda frame: None)
    assert not decided and rec.perception["second_view"] == "agrees"
    hooked.release()
    with pytest.raises(ValueError, match="second_view"):
        PerceptionConfig(second_view="vote")


def test_a_repaired_views_rim_test_still_finds_a_mug_and_refuses_a_square_ring():
    from dataclasses import replace

    from ms_graspcorrect.correction.object_frame import ObjectFrame, _rim_circle
    from ms_graspcorrect.correction.stability import ObjectModel

    from .synthetic_view import box_view

    mug = replace(ObjectModel.from_view(box_view(0.055, 0.055, 0.09, disc=True, handle=0.02)), robust=True)
    frame = ObjectFrame.from_model(mug)
    assert frame.circle and frame.period_deg == 180.0 and abs(frame.extents[0] - 0.055) < 0.003  # a mug, its handle kept
    ring = replace(ObjectModel.from_view(box_view(0.055, 0.055, 0.02, yaw_deg=20.0, hole=0.0286)), robust=True)
    assert _rim_circle(ring) is None and _rim_circle(ring, max_gap_deg=360.0, min_arc_deg=0.0) is None  # beyond it: the corners


def test_an_untrusted_pre_grasp_frame_is_followed_by_earlier_ones_and_exact_frames_need_no_trust(state_env):
    from ms_graspcorrect.correction.seeing import HookEyes

    n = 24
    depth, seg = np.full((n, n), 0.5), np.zeros((n, n), int)
    seg[6:18, 6:18], depth[6:18, 6:18] = 7, 0.4
    seen, missed = _frame(depth, seg), _frame(depth, np.zeros_like(seg))  # the target found, and missed

    def shots(*frames):
        for f in frames:
            if f is None:
                raise AssertionError("rendered a frame it did not need")
            yield f, "tcp"

    env = state_env("StackBlocks-v1")
    eyes = HookEyes(SensingConfig(), PerceptionConfig(repair="always"))  # exact frames, repaired and gated
    eyes.reset(env, 3, 0)
    k, (frame, tcp), conf = eyes.first_trusted(shots(missed, seen, None), 7)
    assert k == 1 and tcp == "tcp" and conf["trusted"] and conf["tried"] == 2 and frame.measured is not None
    k, _, conf = eyes.first_trusted(shots(missed, missed), 7)
    assert k == 0 and not conf["trusted"] and conf["tried"] == 2 and conf["confidence"] == 0.0
    plain = HookEyes(SensingConfig(), PerceptionConfig())  # exact, not repaired: the first frame as it is
    plain.reset(env, 3, 0)
    k, (frame, _), conf = plain.first_trusted(shots(missed, None), 7)
    assert k == 0 and conf is None and frame is missed


def test_a_whole_view_smaller_than_the_part_seen_does_not_cover_it():
    from dataclasses import replace

    from ms_graspcorrect.correction.object_frame import ObjectFrame
    from ms_graspcorrect.correction.stability import ObjectModel
    from ms_graspcorrect.correction.wide_view import covers

    from .synthetic_view import box_view

    mug = ObjectFrame.from_model(ObjectModel.from_view(box_view(0.052, 0.052, 0.09, disc=True)))
    assert covers(mug, mug) and covers(replace(mug, extents=mug.extents - 0.003), mug)  # a pixel of noise
    part = replace(mug, extents=np.array([0.030, 0.020]))
    assert covers(mug, part)  # a whole object is larger than a part of it
    crescent = replace(mug, extents=np.array([0.048, 0.022]))  # PlaceCups-v1: a rim's crescent from higher up
    assert not covers(crescent, mug)


def test_a_cut_off_view_of_outline_only_is_scored_without_error():
    from ms_graspcorrect.correction.stability import ObjectModel, assess
    from ms_graspcorrect.detection.geometry import ObjectView

    n, f = 40, 60.0
    depth, seg = np.full((n, n), 0.50), np.zeros((n, n), int)
    seg[18:20, 10:21], depth[18:20, 10:21] = 5, 0.40  # a strip 2 px thick, 10 cm up: all outline
    seg[18:20, 21:23], depth[18:20, 21:23] = 5, 0.49  # its end 1 cm up, below the layer, against...
    seg[16:22, 23:27], depth[16:22, 23:27] = 9, 0.30  # ... a finger in front of it
    frame = _frame(depth, seg)
    frame.intrinsic[0] = np.array([[f, 0, n / 2], [0, f, n / 2], [0, 0, 1]], np.float32)
    frame.extrinsic[0] = np.array([[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 0.5]], np.float32)
    model = ObjectModel.from_view(ObjectView.from_frame(frame, seg == 5), occluder=seg == 9, layer_z=0.05)
    assert not model.complete and model.edge.all()  # cut off by the finger, and no inside in the layer
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach straight down
    pose[:3, 3] = model.points.mean(0)
    a = assess(model, pose[None], 0.04)  # an empty inside once failed with a zero-size reduction
    assert len(a.stable) == 1


def test_a_noisy_outlines_short_gaps_count_as_touched_but_its_end_does_not():
    from ms_graspcorrect.correction.stability import _fill_gaps

    touch = np.array([[1, 1, 0, 1, 1, 1, 1, 1],   # one bin dropped inside: filled
                      [1, 0, 0, 1, 1, 1, 1, 1],   # two: filled
                      [1, 0, 0, 0, 1, 1, 1, 1],   # three: a real gap, kept
                      [0, 0, 1, 1, 1, 1, 0, 0]], bool)  # past the object's ends: kept
    out = _fill_gaps(touch, 2)
    assert out[0].all() and out[1].all()
    assert (out[2] == touch[2]).all() and (out[3] == touch[3]).all()


def test_a_repaired_views_faces_give_its_axes_past_a_straight_bleed_and_a_disc_has_none():
    from dataclasses import replace

    from ms_graspcorrect.correction.object_frame import _tangent_axes
    from ms_graspcorrect.correction.stability import ObjectModel

    from .synthetic_view import box_view

    view = box_view(0.055, 0.055, 0.02, yaw_deg=20.0, hole=0.0286)
    mask, depth = view.mask.copy(), view.depth.copy()
    ys, xs = np.nonzero(mask)
    k = int(np.argmax(xs + ys))  # a corner; from it a straight spur 7 px wide, 31 deg off the sides
    for t in range(1, 25):
        for w in range(-3, 4):
            mask[int(ys[k] + 0.6 * t + w), int(xs[k] + t)] = True
            depth[int(ys[k] + 0.6 * t + w), int(xs[k] + t)] = depth[ys[k], xs[k]]
    ring = replace(ObjectModel.from_view(replace(view, mask=mask, depth=depth)), robust=True)
    assert abs((_tangent_axes(ring) - 20.0 + 45) % 90 - 45) < 2.0  # a mean of all faces' directions read 3.3 deg off
    disc = replace(ObjectModel.from_view(box_view(0.055, 0.055, 0.09, disc=True)), robust=True)
    assert _tangent_axes(disc) is None


def test_a_noisy_whole_view_takes_its_axes_from_the_nearer_part_view():
    from dataclasses import replace

    from ms_graspcorrect.correction.object_frame import ObjectFrame
    from ms_graspcorrect.correction.stability import ObjectModel
    from ms_graspcorrect.correction.wide_view import along_part_axes

    from .synthetic_view import box_view

    def frame(model):
        f = ObjectFrame.from_model(model)
        return f, float(np.degrees(np.arctan2(f.major[1], f.major[0]))) % 90.0

    wide = replace(ObjectModel.from_view(box_view(0.055, 0.055, 0.02, yaw_deg=20.0, hole=0.0286)), robust=True)
    whole, _ = frame(wide)
    part, part_deg = frame(ObjectModel.from_view(box_view(0.055, 0.055, 0.02, yaw_deg=32.0, hole=0.0286)))
    refit = along_part_axes(whole, wide, part)
    refit_deg = float(np.degrees(np.arctan2(refit.major[1], refit.major[0]))) % 90.0
    assert abs(refit_deg - part_deg) < 0.5 and abs(refit_deg - 32.0) < 1.0
    assert np.all(refit.extents >= whole.extents - 1e-6)  # the same points, along turned axes: no smaller
    mug = ObjectFrame.from_model(replace(ObjectModel.from_view(box_view(0.055, 0.055, 0.09, disc=True)), robust=True))
    assert along_part_axes(mug, wide, part) is mug and along_part_axes(whole, wide, mug) is whole  # round: as it was


def test_a_repaired_views_rim_is_found_past_a_dropout_and_a_handle_is_one_sided():
    from dataclasses import replace

    from ms_graspcorrect.correction.object_frame import _one_sided, _rim_circle
    from ms_graspcorrect.correction.stability import ObjectModel

    from .synthetic_view import box_view

    view = box_view(0.055, 0.055, 0.09, disc=True, handle=0.02)
    h, w = view.mask.shape
    yy, xx = np.mgrid[0:h, 0:w]
    deg = np.degrees(np.arctan2(-(yy - h / 2), xx - w / 2))
    rim_px = 0.0275 * 220.0 / (0.35 - 0.09)  # the rim's radius in pixels (box_view's camera)
    dropout = (np.abs((deg - 200 + 180) % 360 - 180) < 17.5) & (np.hypot(yy - h / 2, xx - w / 2) > 0.8 * rim_px)
    # 35 deg of the rim's outer band lost (a shiny glaze)
    mug = ObjectModel.from_view(replace(view, mask=view.mask & ~dropout))
    assert _rim_circle(mug) is None  # the exact view's rule: no gap over 25 deg
    found = _rim_circle(replace(mug, robust=True))
    assert found is not None and abs(found[1] - 0.0275) < 0.002
    a = np.radians(np.r_[np.linspace(-20, 20, 9)])
    assert _one_sided(np.c_[np.cos(a), np.sin(a)])  # a handle: one side
    corners = np.radians([45, 135, 225, 315])
    assert not _one_sided(np.c_[np.cos(corners), np.sin(corners)])  # a square's corners: all round


def test_a_mugs_second_look_that_loses_its_rim_registers_instead_of_turning_it_round():
    """The mug has not moved; at the second look a dropout of 90 deg costs its rim circle. Its
    frames are then of two kinds (a rim's centre, a rectangle's about rim and handle): compared,
    they read a move of millimetres and a turn of about 150 deg (the exact views' rule, shown for
    contrast); on a repaired view its points are registered instead and read no move."""
    from dataclasses import replace

    from ms_graspcorrect.correction.look_again import object_move
    from ms_graspcorrect.correction.object_frame import ObjectFrame
    from ms_graspcorrect.correction.stability import ObjectModel

    from .synthetic_view import box_view

    view = box_view(0.055, 0.055, 0.09, disc=True, handle=0.02)
    before = ObjectFrame.from_model(replace(ObjectModel.from_view(view), robust=True))
    assert before.circle and before.polarity  # a mug: its rim and its handle
    h, w = view.mask.shape
    yy, xx = np.mgrid[0:h, 0:w]
    deg = np.degrees(np.arctan2(-(yy - h / 2), xx - w / 2))
    rim_px = 0.0275 * 220.0 / (0.35 - 0.09)
    dropout = (np.abs((deg - 200 + 180) % 360 - 180) < 45) & (np.hypot(yy - h / 2, xx - w / 2) > 0.8 * rim_px)
    now = ObjectModel.from_view(replace(view, mask=view.mask & ~dropout))
    look = dict(frame=before, whole=True)
    shift, turn, how = object_move(look, now)  # the exact views' rule: the two frames compared
    assert how == "frames" and not ObjectFrame.from_model(now).circle
    assert 1000 * np.linalg.norm(shift) > 5 and abs(turn) > 90  # a move that did not happen
    shift, turn, how = object_move(look, replace(now, robust=True))
    assert how == "registered: frames differ"
    assert 1000 * np.linalg.norm(shift) < 1.5 and abs(turn) < 2
