"""A peg longer than the view: which of its ends the view sees, where a grasp lies from them,
earlier frames that see the rest, and the grasp prior and the choice on such views (a real depth
image and mask of a box seen straight down, ``synthetic_view``)."""

from __future__ import annotations

import numpy as np
import pytest

from ms_graspcorrect.correction.grasp_choice import choose_grasp
from ms_graspcorrect.correction.grasp_prior import ObjectFrame, fit_prior, grasp_features
from ms_graspcorrect.correction.stability import ObjectModel, assess
from ms_graspcorrect.correction.wide_view import agreement, extend_frame, look_back
from tests.correction.synthetic_view import box_view, top_down_tcp

# A 20 cm peg along x, its dark head at +x. Seen from above x = -0.1 (above its tail) the view
# (28 cm wide at the top face) runs out at x = +0.04: the head is cut off by the image's border.
PEG = dict(length=0.2, width=0.04, height=0.04, dark_end=True)
TAIL_VIEW = dict(PEG, camera_xy=(-0.1, 0.0))
HEAD_VIEW = dict(PEG, camera_xy=(0.1, 0.0))


def model_of(**view) -> ObjectModel:
    return ObjectModel.from_view(box_view(**view))


def test_a_cut_off_view_tells_the_peg_s_own_end_from_where_the_view_stops():
    """On the tail's view the bright tail end is the peg's own, the head is cut by the border:
    a grasp's distance from the tail is measured (to 2 mm), its distance from the head is not."""
    m = model_of(**TAIL_VIEW)
    assert not m.complete
    frame = ObjectFrame.from_model(m)
    assert frame.polarity and frame.major[0] < -0.99  # toward the bright tail (-x)
    assert frame.ends == (False, True) and not frame.measurable
    dark, bright = frame.from_ends(np.array([[-0.05, 0.0], [0.0, 0.0]]))
    assert np.isnan(dark).all()
    assert bright == pytest.approx([0.05, 0.10], abs=0.002)
    whole = ObjectFrame.from_model(model_of(**PEG))
    assert whole.ends == (True, True) and whole.measurable
    assert whole.from_ends(np.array([[-0.05, 0.0]]))[0] == pytest.approx([0.15], abs=0.002)  # from the head


def test_earlier_frames_supply_the_other_end_and_the_centre():
    """The head's view (an earlier frame, from elsewhere) supplies the end o_t(g)-W cuts off: the
    frame is then whole along the peg, with its centre between the two ends."""
    near = model_of(**TAIL_VIEW)
    frame = ObjectFrame.from_model(near)
    head = box_view(**HEAD_VIEW)
    assert agreement(near, head) > 0.9  # the peg did not move between the two frames
    extended = extend_frame(frame, near, [ObjectModel.from_view(head)])
    assert extended.ends == (True, True) and extended.whole
    assert extended.center == pytest.approx([0.0, 0.0], abs=0.002)
    assert extended.extents[0] == pytest.approx(0.2, abs=0.004)
    # look_back renders earlier frames on demand, nearest first, and stops at a whole one.
    seen = []

    def render(k):
        seen.append(k)
        return _frame(box_view(**PEG))

    found, k = look_back(render, 1, np.array([99]), top_down_tcp(-0.05, 0.0, 0.02, 90), near)
    assert k == 10 and seen == [10] and found.whole
    assert found.center == pytest.approx([0.0, 0.0], abs=0.002)


def test_an_earlier_frame_of_a_moved_object_is_not_used():
    near = model_of(**TAIL_VIEW)
    moved = box_view(**dict(PEG, center=(0.0, 0.06)))
    assert agreement(near, moved) < 0.5
    frame, k = look_back(lambda k: _frame(moved), 1, np.array([99]), top_down_tcp(-0.05, 0.0, 0.02, 90), near)
    assert k is None and not frame.whole


def test_the_prior_places_a_grasp_from_the_seen_end_on_a_cut_off_view():
    """Demonstrations hold the peg 5 cm from its tail, seen on cut-off views: the prior keeps that
    distance; on another cut-off view a grasp at the peg's middle is outside it (only the yaw was
    checked there before) and is corrected to 5 cm from the tail, not to the middle of what is seen."""
    demos = [(model_of(**TAIL_VIEW), top_down_tcp(-0.05 + dx, 0.0, 0.02, 90)) for dx in (-0.004, 0.0, 0.002, 0.004, 0.006)]
    prior = fit_prior(demos, "peg-task")
    assert prior.ends["bright"][0] == pytest.approx(0.05, abs=0.003) and "dark" not in prior.ends
    m = model_of(**TAIL_VIEW)
    frame = ObjectFrame.from_model(m)
    at = lambda x: grasp_features(frame, m, top_down_tcp(x, 0.0, 0.02, 90)[None])  # noqa: E731
    assert prior.accepts(at(-0.05), frame, m.complete)[0] and not prior.accepts(at(0.0), frame, m.complete)[0]
    choice = choose_grasp(m, top_down_tcp(0.0, 0.0, 0.02, 90), half_span=0.04, prior=prior)
    assert not choice.keep and "prior" in choice.reason
    assert choice.pose[0, 3] == pytest.approx(-0.05, abs=0.01)


def test_a_finger_on_a_large_object_is_landed_even_where_its_interior_was_thinned():
    """Close up, a peg's interior is thinned to 200 points (about 2.5 in a finger's footprint):
    a finger whose footprint lies on the peg still counts as landed on it."""
    m = model_of(**dict(PEG, camera_height=0.2))
    assert np.isfinite(m.density)
    on_peg = top_down_tcp(-0.05, -0.032, 0.02, 90)  # jaws 4 cm each way: the +y finger comes down at y = +0.009
    a = assess(m, on_peg[None], half_span=0.04)
    assert not a.stable[0] and a.reason[0] == "jaw-on-object", a.summary(0)
    assert assess(m, top_down_tcp(-0.05, 0.0, 0.02, 90)[None], half_span=0.04).stable[0]


def _frame(view):
    """A one-env camera frame (what the hook renders) holding ``view``, the target's id 1."""
    from ms_graspcorrect.cameras import CameraFrame

    seg = np.where(view.mask, 1, 0).astype(np.int32)
    return CameraFrame(rgb=view.rgb[None], depth=view.depth[None], segmentation=seg[None],
                       intrinsic=view.intrinsic[None], extrinsic=view.extrinsic[None], cam2world_gl=np.eye(4)[None])


def test_the_second_look_follows_a_ring_it_sees_only_in_part():
    """The grasp was chosen on a whole view of a square ring; at the second look a finger hides
    a wall (a third of the mask cut off) and the ring has moved 8 mm and turned 5 deg: what is seen
    is registered onto the whole view (2-D ICP) and gives that move, to 1 mm and 1 deg."""
    from ms_graspcorrect.correction.look_again import moved_with, registered_motion

    ring = dict(length=0.055, width=0.055, height=0.02, hole=0.029)
    before = ObjectFrame.from_model(model_of(**ring))
    view = box_view(**dict(ring, center=(0.006, -0.0053), yaw_deg=5.0))
    cut = view.mask.copy()
    cols = np.nonzero(view.mask.any(0))[0]
    cut[:, : cols.min() + (cols.max() - cols.min()) // 3] = False  # a finger over the ring's -x wall
    occluder = view.mask & ~cut
    from dataclasses import replace

    depth = np.where(occluder, view.depth - 0.05, view.depth).astype(np.float32)  # the finger, nearer
    part = ObjectModel.from_view(replace(view, mask=cut, depth=depth), occluder=occluder)
    assert not part.complete
    shift, turn = registered_motion(before, part)
    assert shift == pytest.approx([0.006, -0.0053], abs=0.001)
    assert turn == pytest.approx(5.0, abs=1.0)
    grasp = top_down_tcp(-0.021, 0.0, 0.012, 0)
    followed = moved_with(grasp, before.center, shift, turn)
    a = np.radians(5.0)
    expect = np.array([0.006, -0.0053]) + np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ [-0.021, 0.0]
    assert followed[:2, 3] == pytest.approx(expect, abs=0.0015)
    assert registered_motion(before, ObjectModel.from_view(box_view(**dict(PEG, camera_xy=(0.0, 0.0))))) is None  # another object
