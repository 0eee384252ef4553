"""The stability model, the grasp prior and the minimal correction on views whose answers are known
(a box seen straight down by a pinhole camera: a real depth image and mask)."""

from __future__ import annotations

import numpy as np
import pytest

from ms_graspcorrect.correction.grasp_choice import choose_grasp, route_override
from ms_graspcorrect.correction.grasp_prior import GraspPrior, ObjectFrame, fit_prior, grasp_features
from ms_graspcorrect.correction.stability import ObjectModel, assess
from tests.correction.synthetic_view import box_view, top_down_tcp

CUBE = dict(length=0.04, width=0.04, height=0.04)
PEG = dict(length=0.2, width=0.04, height=0.04)
BAR = dict(length=0.2, width=0.02, height=0.04)  # thin enough to be closed on far past the cone


def model_of(**box) -> ObjectModel:
    return ObjectModel.from_view(box_view(**box))


@pytest.mark.parametrize("box, turn, shift, stable, reason", [
    (CUBE, 0, 0.0, True, ""), (CUBE, 10, 0.01, True, ""), (CUBE, 30, 0.0, True, ""),
    (BAR, 55, 0.0, False, "not-antipodal"), (CUBE, 0, 0.035, False, "nothing-between-jaws"),
    (CUBE, 0, 0.018, False, "off-centre-torque"),
])
def test_stability_model(box, turn, shift, stable, reason):
    """Closing across a 4 cm cube: square, turned inside the friction cone (49 deg with
    ManiSkill's Panda pads) and centred holds; beside the cube or at its very edge it does not,
    nor across a thin bar turned past the cone."""
    a = assess(model_of(**box), top_down_tcp(shift, 0.0, 0.02, 90 + turn)[None], half_span=0.04)
    assert bool(a.stable[0]) is stable and a.reason[0] == reason, a.summary(0)
    if stable or reason == "not-antipodal":
        assert a.face_deg[0] == pytest.approx(turn, abs=5)


def test_a_finger_coming_down_on_a_rings_wall_is_not_a_grasp():
    """A 7 cm square ring with a 4 cm hole, jaws open to 5.5 cm: closing along y just inside the
    hole by the -x wall puts both fingers on the +-y walls (the slab's outermost outline is the
    hole's edge, 40 mm apart, which used to pass as a stable 41 mm grasp); closing across the
    -x wall, one finger in the hole, is a grasp."""
    ring = model_of(length=0.07, width=0.07, height=0.02, hole=0.04)
    on_walls = assess(ring, top_down_tcp(-0.0184, 0.0, 0.012, 90)[None], half_span=0.0275)
    assert not on_walls.stable[0] and on_walls.reason[0] == "jaw-on-object", on_walls.summary(0)
    wall = assess(ring, top_down_tcp(-0.0275, 0.0, 0.012, 0)[None], half_span=0.0275)
    assert wall.stable[0], wall.summary(0)
    assert wall.width[0] == pytest.approx(0.015, abs=0.003)


def test_a_correction_grasps_at_least_as_deep_as_the_detector():
    """A grasp on a 4 cm tall bar with the pads' lower 8 mm on it passes the stability model on
    depth, but corrected for its turn (past the cone) the re-grasp goes 12 mm down its top (a
    shallow re-grasp slipped off cups)."""
    bar = model_of(**BAR)
    shallow = top_down_tcp(0.0, 0.0, 0.04 - 0.008 + 0.0095, 90 + 55)
    assert assess(bar, shallow[None], half_span=0.04).overlap[0] == pytest.approx(0.008, abs=0.001)
    choice = choose_grasp(bar, shallow, half_span=0.04)
    assert not choice.keep and choice.reason == "policy grasp not-antipodal"
    assert choice.pose[2, 3] == pytest.approx(0.04 - 0.012, abs=0.002)


def test_too_shallow_and_too_wide_grasps_are_unstable():
    m = model_of(**CUBE)
    shallow = assess(m, top_down_tcp(0, 0, 0.052, 90)[None], half_span=0.04)
    assert shallow.reason[0] == "too-shallow"
    narrow_jaws = assess(m, top_down_tcp(0, 0, 0.02, 90)[None], half_span=0.02)
    assert narrow_jaws.reason[0] == "too-wide"


@pytest.mark.parametrize("gap_mm", [1.5, 0.7, -1.5])
def test_a_noisy_face_near_the_fingertips_is_placed_by_its_surface_on_a_repaired_view(gap_mm):
    """The fingertips ``gap_mm`` above a 4 cm cube's top (negative: under it). Exactly, the model
    is the whole mask either way (above: no layer, the whole mask; under: the top face is the
    layer, which is all the mask this view has). With 1 mm of depth noise per pixel, or five
    pixels lifted 3 mm (within the 3 mm band: placed by the surface around them) or 5 mm (past it:
    specks under 16 px), the per-pixel layer is a part of the face (PegInsertionSide-v1 seeds 4002
    and 2007: every grasp on it had nothing between its jaws); on a repaired view
    (:mod:`.noisy_layer`) the model is the whole mask again. Not at 0.7 mm under: the median's
    own noise (about a quarter of the pixels') still drops a few pixels out of the layer there,
    and holes in a layer are not closed (specks above an unseen face are dropped)."""
    from dataclasses import replace

    view = box_view(**CUBE)
    layer_z = 0.04 + gap_mm / 1000
    whole = ObjectModel.from_view(view, layer_z=layer_z)
    ys, xs = np.nonzero(view.mask)
    at = np.linspace(0, len(ys) - 1, 7).astype(int)[1:-1]  # five pixels spread over the top
    grasp = top_down_tcp(0.0, 0.0, layer_z + 0.0095, 90)[None]  # fingertips a pad half-length under the TCP
    noisy = np.where(view.mask, view.depth + np.random.default_rng(0).normal(0.0, 0.001, view.depth.shape), view.depth)
    seen = [noisy]
    if gap_mm > 0:  # lifted specks stand out only above an unseen face
        for lift in (0.003, 0.005):
            lifted = view.depth.copy()
            lifted[ys[at], xs[at]] -= lift  # nearer the camera
            seen.append(lifted)
            per_pixel = ObjectModel.from_view(replace(view, depth=lifted), layer_z=layer_z)
            assert len(per_pixel.points) == 5 and assess(per_pixel, grasp, half_span=0.04).reason[0] == "nothing-between-jaws"
    for depth in seen:
        d = depth.astype(np.float32)
        per_pixel = ObjectModel.from_view(replace(view, depth=d), layer_z=layer_z)  # specks, or a face full of holes
        assert (len(per_pixel.points), per_pixel.edge.sum()) != (len(whole.points), whole.edge.sum())
        repaired = ObjectModel.from_view(replace(view, depth=d, repaired=True), layer_z=layer_z)
        assert len(repaired.points) == len(whole.points) and repaired.edge.sum() == whole.edge.sum()
        assert np.ptp(repaired.points[:, 0]) == pytest.approx(0.04, abs=0.003)
        assert assess(repaired, grasp, half_span=0.04).reason[0] != "nothing-between-jaws"


def test_a_flying_point_above_a_repaired_top_face_does_not_deepen_a_shallow_grasp():
    """The pads overlap a cube's top 5.5 mm (too shallow); one pixel under them reads 1.5 mm
    higher (a stereo camera's noise). On the exact view that pixel is the top, and the grasp
    passes; on a repaired one the top is the slab's third highest point, and it stays shallow."""
    from dataclasses import replace

    cube = model_of(**CUBE)
    points = cube.points.copy()
    points[np.argmin(np.linalg.norm(points[:, :2], axis=1)), 2] += 0.0015  # the point nearest the centre
    flying = replace(cube, points=points)
    grasp = top_down_tcp(0, 0, 0.04 - 0.0055 + 0.0095, 90)[None]
    assert assess(flying, grasp, half_span=0.04).stable[0]  # exact rules: the point is the top
    shallow = assess(replace(flying, robust=True), grasp, half_span=0.04)
    assert shallow.reason[0] == "too-shallow" and shallow.overlap[0] == pytest.approx(0.0055, abs=0.0005)


def test_the_gate_keeps_a_stable_grasp_and_corrects_only_the_turn():
    m = model_of(**CUBE)
    kept = choose_grasp(m, top_down_tcp(0.008, 0.005, 0.02, 95), half_span=0.04)
    assert kept.keep and kept.reason == "policy-grasp-stable"
    bar = model_of(**BAR)
    fixed = choose_grasp(bar, top_down_tcp(0.008, 0.0, 0.02, 90 + 55), half_span=0.04)
    assert not fixed.keep and fixed.reason == "policy grasp not-antipodal"
    turn = np.degrees(np.arccos(np.clip(fixed.pose[:3, 1] @ top_down_tcp(0, 0, 0, 145)[:3, 1], -1, 1)))
    assert 20 <= turn <= 56  # turned back inside the cone (or square), not further
    assert np.linalg.norm(fixed.pose[:2, 3] - [0.008, 0.0]) < 0.01  # and hardly moved


def test_without_a_prior_a_long_object_is_not_regrasped_at_its_centre():
    """A bar held half a half-length behind its centre, turned 55 deg: the correction turns the
    jaws back inside the cone and stays where the policy held it along the bar."""
    m = model_of(**BAR)
    policy = top_down_tcp(-0.05, 0.0, 0.02, 90 + 55)
    choice = choose_grasp(m, policy, half_span=0.04)
    assert not choice.keep and choice.chosen["source"] == "minimal"
    assert abs(choice.pose[0, 3] - (-0.05)) < 0.012, choice.pose[:3, 3]  # not moved to x = 0
    assert choice.chosen["face_deg"] <= 35


def test_a_prior_moves_a_centre_grasp_to_where_the_demonstrations_grasp():
    """Demonstrations hold the peg behind its centre, away from its dark head (+x): a centred
    grasp, stable as it is, is moved there; one already there is kept."""
    head_right = dict(PEG, dark_end=True)
    demos = [(model_of(**dict(head_right, yaw_deg=yaw)), _rotated_tcp(-0.05, yaw)) for yaw in (-20, -5, 0, 10, 30)]
    prior = fit_prior(demos, "peg-task", source="synthetic")
    assert prior.signed and abs(prior.across[0]) == pytest.approx(0.5, abs=0.05)
    m = model_of(**head_right)
    centre = choose_grasp(m, top_down_tcp(0.0, 0.0, 0.02, 90), half_span=0.04, prior=prior)
    assert not centre.keep and "prior" in centre.reason
    assert centre.pose[0, 3] == pytest.approx(-0.05, abs=0.015)  # toward the tail, not the head
    there = choose_grasp(m, top_down_tcp(-0.048, 0.0, 0.02, 90), half_span=0.04, prior=prior)
    assert there.keep
    mirrored = choose_grasp(m, top_down_tcp(0.048, 0.0, 0.02, 90), half_span=0.04, prior=prior)
    assert not mirrored.keep and mirrored.pose[0, 3] < 0  # the same offset at the head's end is wrong


def test_a_learned_routes_grasp_overrides_a_kept_one_only_when_far_and_stable():
    """GCBC's grasp on a peg 40 mm from a stable grasp the gate kept re-grasps there; 5 mm away, or
    past the peg's end (nothing between the jaws), the kept grasp stays."""
    m = model_of(**PEG)
    policy = top_down_tcp(0.0, 0.0, 0.02, 90)
    assert choose_grasp(m, policy, half_span=0.04).keep
    over = route_override(m, policy, 0.04, None, top_down_tcp(-0.04, 0.0, 0.02, 90), min_shift=0.01)
    assert over is not None and not over.keep and over.reason.startswith("gcbc-override: its grasp is 40 mm")
    assert over.pose[0, 3] == pytest.approx(-0.04) and over.chosen["source"] == "gcbc"
    assert route_override(m, policy, 0.04, None, top_down_tcp(-0.005, 0.0, 0.02, 90), min_shift=0.01) is None
    assert route_override(m, policy, 0.04, None, top_down_tcp(0.14, 0.0, 0.02, 90), min_shift=0.01) is None


def test_prior_tolerances_from_floors_and_from_outcomes():
    """Identical demonstrations: the floors admit a 20 deg turn. Labelled attempts: the tolerance
    is how far the successes reach, with no floor."""
    m = model_of(**BAR)
    demos = [(m, top_down_tcp(0.0, 0.0, 0.02, 90))] * 5
    turned = grasp_features(ObjectFrame.from_model(m), m, top_down_tcp(0.0, 0.0, 0.02, 90 + 20)[None])
    frame = ObjectFrame.from_model(m)
    assert fit_prior(demos, "bar").accepts(turned, frame)[0]
    shifts = np.linspace(-0.04, 0.04, 9)  # along the bar (across the closing line): solved within 2 cm
    attempts = [(m, top_down_tcp(x, 0.0, 0.02, 90)) for x in shifts]
    prior = fit_prior(attempts, "bar", outcomes=[abs(y) <= 0.02 + 1e-9 for y in shifts])
    assert prior.tolerance_from == "outcomes" and prior.across[0] == 0.0
    half = ObjectFrame.from_model(m).extents[0] / 2
    assert prior.across[1] == pytest.approx(0.02 / half, rel=0.15)
    with pytest.raises(ValueError, match="outcomes for"):
        fit_prior(attempts, "bar", outcomes=[True])


def test_a_finger_hiding_one_sides_outline_on_a_cut_off_view_is_not_a_patch_off_the_object():
    """On a cut-off view a finger may hide a stretch of one side's outline while the object's top
    is seen up to it: the pad's bins there cannot tell, so a centred grasp on a peg stays stable.
    A view claiming to be complete with the same gap, or pads past the peg's end, do not."""
    from dataclasses import replace

    m = model_of(**PEG)
    xy = m.points[:, :2]
    gap = m.edge & (xy[:, 1] < -0.015) & (xy[:, 0] > -0.003) & (xy[:, 0] < 0.012)  # most of the pad
    keep = ~gap
    cut = replace(m, points=m.points[keep], colors=m.colors[keep], edge=m.edge[keep], tangent=m.tangent[keep],
                  straight=m.straight[keep], hidden_edge=m.hidden_edge[keep], complete=False)
    grasp = top_down_tcp(0.0, 0.0, 0.02, 90)[None]
    assert assess(m, grasp, half_span=0.04).stable[0]
    a = assess(cut, grasp, half_span=0.04)
    assert a.stable[0], a.summary(0)
    full = assess(replace(cut, complete=True), grasp, half_span=0.04)
    assert not full.stable[0] and full.reason[0] == "patch-off-object"
    past_end = assess(cut, top_down_tcp(0.105, 0.0, 0.02, 90)[None], half_span=0.04)
    assert not past_end.stable[0] and past_end.reason[0] == "patch-off-object", past_end.summary(0)


def test_a_cut_off_cups_centre_comes_from_its_rim_so_its_offset_is_checked():
    """A 6 cm cup whose view runs out of the image: its centre and size are fitted to the visible
    rim, so a grasp 2 cm off its centre is measured (and refused by a centred prior) instead of
    going unchecked as on other cut-off views."""
    view = box_view(length=0.06, width=0.06, height=0.05, disc=True, center=(0.0, 0.10), camera_xy=(0.0, 0.0),
                    camera_height=0.3)
    m = ObjectModel.from_view(view)
    assert not m.complete
    frame = ObjectFrame.from_model(m)
    assert frame.circle and frame.period_deg is None
    assert np.linalg.norm(frame.center - [0.0, 0.10]) < 0.002 and frame.extents[0] == pytest.approx(0.06, abs=0.003)
    demos = [(ObjectModel.from_view(box_view(length=0.06, width=0.06, height=0.05, disc=True)),
              top_down_tcp(0.0, 0.0, 0.04, 90))] * 3
    prior = fit_prior(demos, "cup")
    centred, off = (grasp_features(frame, m, top_down_tcp(x, 0.10, 0.04, 90)[None]) for x in (0.0, 0.02))
    assert prior.accepts(centred, frame, m.complete)[0] and not prior.accepts(off, frame, m.complete)[0]
    for box in (dict(length=0.06, width=0.06), dict(length=0.09, width=0.03)):  # cut-off boxes are not cups
        cut = ObjectModel.from_view(box_view(height=0.05, center=(0.0, 0.10), camera_xy=(0.0, 0.0), camera_height=0.3, **box))
        assert not cut.complete and not ObjectFrame.from_model(cut).circle


@pytest.mark.parametrize("yaw", [0.0, 70.0, -150.0])
def test_a_mugs_frame_is_its_bodys_rim_and_points_to_its_handle(yaw):
    """A 5.6 cm mug with a 1.6 cm handle: the frame's centre is the body's (the handle pulls its
    minimum-area rectangle's centre 4-5 mm off), its axis points to the handle, and a prior fitted
    from grasps closing across the body (clear of the handle) refuses one closing through the handle
    and one 10 mm off the body's centre toward it."""
    import cv2

    def mug(turn: float) -> ObjectModel:
        return ObjectModel.from_view(box_view(length=0.056, width=0.056, height=0.07, disc=True, handle=0.016,
                                              yaw_deg=turn))

    m = mug(yaw)
    frame = ObjectFrame.from_model(m)
    a = np.radians(yaw)
    assert frame.circle and frame.polarity and frame.period_deg == 180.0
    assert np.linalg.norm(frame.center) < 0.002 and frame.extents[0] == pytest.approx(0.056, abs=0.003)
    assert frame.major @ [np.cos(a), np.sin(a)] > 0.99
    assert np.linalg.norm(cv2.minAreaRect(m.points[:, :2].astype(np.float32))[0]) > 0.004  # what the frame used to be
    demos = [(mug(t), top_down_tcp(0.0, 0.0, 0.055, t + 90)) for t in (0.0, 40.0, 200.0)]
    prior = fit_prior(demos, "mug")
    assert prior.yaw is not None and prior.signed
    ok = lambda tcp: bool(prior.accepts(grasp_features(frame, m, tcp[None]), frame, m.complete)[0])  # noqa: E731
    assert ok(top_down_tcp(0.0, 0.0, 0.055, yaw + 90))
    assert not ok(top_down_tcp(0.0, 0.0, 0.055, yaw))  # a finger through the handle
    assert not ok(top_down_tcp(0.01 * np.cos(a), 0.01 * np.sin(a), 0.055, yaw + 90))


@pytest.mark.parametrize("yaw", [0.0, 20.0, -35.0])
def test_a_cross_frame_follows_its_arms_not_its_minimum_area_rectangle(yaw):
    """A plus shape's minimum-area rectangle is turned 45 deg from its arms; the frame follows the
    arms' faces, so a grasp across one arm has the yaw of a grasp across a cube's faces."""
    import cv2

    m = model_of(length=0.041, width=0.014, height=0.03, yaw_deg=yaw, cross=True)
    frame = ObjectFrame.from_model(m)
    turned = lambda deg: abs((deg + 45) % 90 - 45)  # noqa: E731  (distance to the nearest multiple of 90)
    ang = np.degrees(np.arctan2(frame.major[1], frame.major[0]))
    assert turned(ang - yaw) < 3 and frame.period_deg == 90.0
    assert frame.extents == pytest.approx([0.041, 0.041], abs=0.003)
    rect = cv2.minAreaRect(m.points[:, :2].astype(np.float32))[2]
    assert turned(rect - yaw) > 30  # what the frame used to be
    f = grasp_features(frame, m, top_down_tcp(0.0, 0.0, 0.02, yaw + 90)[None])
    assert turned(float(f["yaw"][0])) < 3


def _rotated_tcp(along: float, yaw_deg: float) -> np.ndarray:
    a = np.radians(yaw_deg)
    return top_down_tcp(along * np.cos(a), along * np.sin(a), 0.02, 90 + yaw_deg)


def test_prior_file_round_trip_and_bad_files(tmp_path):
    demos = [(model_of(**CUBE), top_down_tcp(0.0, 0.0, 0.02, 90))] * 3
    prior = fit_prior(demos, "cube-task")
    path = prior.save(tmp_path / "cube.json")
    assert GraspPrior.load(path) == prior
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a grasp prior"):
        GraspPrior.load(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="no successful demonstration"):
        fit_prior([], "cube-task")


def test_object_frame_from_perception():
    frame = ObjectFrame.from_model(model_of(**dict(PEG, yaw_deg=30, dark_end=True)))
    assert frame.period_deg == 180 and frame.polarity
    assert frame.extents[0] == pytest.approx(0.2, abs=0.01) and frame.extents[1] == pytest.approx(0.04, abs=0.005)
    assert frame.major @ [np.cos(np.radians(30)), np.sin(np.radians(30))] < -0.99  # toward the bright end, away from the head
    cube = ObjectFrame.from_model(model_of(**dict(CUBE, yaw_deg=20)))
    assert cube.period_deg == 90
    f = grasp_features(cube, model_of(**dict(CUBE, yaw_deg=20)), top_down_tcp(0, 0, 0.02, 20 + 90)[None])
    assert f["yaw"][0] == pytest.approx(0.0, abs=2) or f["yaw"][0] == pytest.approx(90.0, abs=2)


def test_a_vlm_proposal_is_checked_by_the_same_model():
    """A VLM's contacts win when stable (they carry the instruction's intent), and are passed
    over for the nearest stable grasp when not."""
    m = model_of(**BAR)
    policy = top_down_tcp(0.02, 0.0, 0.02, 90 + 55)  # turned past the cone: corrected
    good = top_down_tcp(-0.03, 0.0, 0.02, 90)
    bad = top_down_tcp(0.0, 0.0, 0.02, 90 + 58)
    chosen = choose_grasp(m, policy, 0.04, proposals=[("vlm", good)], prefer_proposal=True)
    assert chosen.chosen["source"] == "vlm" and np.allclose(chosen.pose, good)
    called = []
    refused = choose_grasp(m, policy, 0.04, proposals=lambda nothing_found: called.append(1) or [("vlm", bad)], prefer_proposal=True)
    assert called and refused.chosen["source"] == "minimal"
    kept = choose_grasp(m, top_down_tcp(0.02, 0.0, 0.02, 90), 0.04, proposals=lambda nothing_found: called.append(2) or [])
    assert kept.keep and called == [1]  # a kept grasp asks for no proposal (no detection, no VLM call)
