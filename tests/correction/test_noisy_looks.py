"""The hook's looks at an object on noisy (repaired) views: several earlier whole views pooled
for its frame, and the second look's registration started from the frames' turn."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ms_graspcorrect.cameras import CameraFrame
from ms_graspcorrect.correction import look_again
from ms_graspcorrect.correction.object_frame import ObjectFrame
from ms_graspcorrect.correction.stability import ObjectModel
from ms_graspcorrect.correction.wide_view import along_part_axes, centred_with_neighbours, look_back, pooled, voted_frame
from ms_graspcorrect.detection.geometry import ObjectView

from .synthetic_view import box_view

RING = dict(length=0.055, width=0.055, height=0.02, hole=0.0286)
TARGET = 7


def _shot(center, yaw_deg=20.0, view: ObjectView | None = None) -> CameraFrame:
    """A repaired frame (depth measured everywhere) of ``view`` (default: the square ring at ``center``)."""
    v = view or box_view(**RING, yaw_deg=yaw_deg, center=center, camera_xy=(0.0, 0.0), camera_height=0.45)
    seg = np.where(v.mask, TARGET, 0).astype(np.int32)
    return CameraFrame(v.rgb[None], v.depth[None], seg[None], v.intrinsic[None], v.extrinsic[None],
                       np.eye(4, dtype=np.float32)[None], measured=(v.depth > 0)[None])


def _noisy(view: ObjectView, rng, complete: bool = True) -> ObjectModel:
    """A repaired view's model of ``view`` with every point 1.5 mm off in the plane (a noisy camera)."""
    m = replace(ObjectModel.from_view(view), robust=True, complete=complete)
    pts = m.points.copy()
    pts[:, :2] += rng.normal(0.0, 0.0015, (len(pts), 2))
    return replace(m, points=pts)


def _model(frame: CameraFrame) -> ObjectModel:
    mask = frame.segmentation[0] == TARGET
    return ObjectModel.before_grasp(ObjectView.from_frame(frame, mask), frame.segmentation[0], np.array([1]), np.eye(4))


def test_a_noisy_whole_views_centre_is_pooled_with_its_neighbours_until_the_object_moved():
    """Three earlier frames see the ring whole, each 1-2 mm off where it is (the noise of one
    frame); pooled, their centre is nearer the truth than the first's, and their points are all
    of theirs. A frame in which the ring lies elsewhere (it moved) ends the pooling."""
    part_model = _model(_shot((0.0, 0.0)))
    part = ObjectFrame.from_model(part_model)
    frames = {10: _shot((0.0015, 0.0005)), 11: _shot((-0.0015, 0.0)), 12: _shot((0.0003, -0.0008))}
    wide = _model(frames[10])
    assert wide.robust and wide.complete
    whole = along_part_axes(ObjectFrame.from_model(wide), wide, part)
    args = (part_model, part, TARGET, np.array([1]), np.eye(4), 12, 0.9)
    out = pooled(frames.get, 10, whole, *args)
    assert np.linalg.norm(out.center) < 0.5 * np.linalg.norm(whole.center)
    assert len(out.points) > 2.5 * len(whole.points)
    assert whole.views == 1 and out.views == 3  # the record says how many frames its centre is the mean of
    frames[11] = _shot((0.02, 0.0))  # the ring has moved: nothing further back is the same ring
    assert pooled(frames.get, 10, whole, *args) is whole


def test_a_pooled_frame_keeps_a_long_objects_ends_where_they_were_seen():
    """A peg (a dark head) seen whole on three noisy frames 1-2 mm apart along it: pooling moves
    the centre, and the span of its ends moves with it (it stayed the first frame's, so the
    distances from the ends were off by the centre's move)."""
    peg = dict(length=0.1, width=0.02, height=0.02, dark_end=True, camera_xy=(0.0, 0.0), camera_height=0.45)
    shot = lambda c: _shot(None, view=box_view(**peg, center=c))  # noqa: E731
    part_model = _model(shot((0.0, 0.0)))
    part = ObjectFrame.from_model(part_model)
    frames = {10: shot((0.002, 0.0)), 11: shot((-0.001, 0.0)), 12: shot((0.0005, 0.0))}
    wide = _model(frames[10])
    whole = along_part_axes(ObjectFrame.from_model(wide), wide, part)
    assert whole.period_deg == 180.0 and whole.polarity
    out = pooled(frames.get, 10, whole, part_model, part, TARGET, np.array([1]), np.eye(4), 12, 0.9)
    assert np.linalg.norm(out.center - whole.center) > 0.0005  # the centre moved
    ends = lambda f: f.center[None] + np.outer(f.span, f.major)  # noqa: E731
    assert np.allclose(ends(out), ends(whole), atol=1e-9)


def test_a_noisy_view_that_sees_the_object_whole_takes_its_centre_from_its_neighbours_too():
    """o_t(g)-W sees the ring whole, 1.5 mm off where it is; the two frames before it (the ones
    the vote reads) see it whole too, each off its own way. Its centre is their mean, nearer the
    truth; its axes, extents and points stay its own. An exact view, or a neighbour that reads
    another kind of outline (a rim), is not pooled with."""
    model = _model(_shot((0.0015, 0.0005)))
    assert model.robust and model.complete
    frame = ObjectFrame.from_model(model)
    frames = {1: _shot((-0.0015, 0.0)), 2: _shot((0.0003, -0.0008))}
    out, k = look_back(frames.get, TARGET, np.array([1]), np.eye(4), model)
    assert k is None and out.views == 3
    assert np.linalg.norm(out.center) < 0.5 * np.linalg.norm(frame.center)
    assert np.allclose(out.major, frame.major) and np.allclose(out.extents, frame.extents) and np.array_equal(out.points, frame.points)
    exact = replace(model, robust=False)
    assert look_back(frames.get, TARGET, np.array([1]), np.eye(4), exact)[0].views == 1
    mug = _model(_shot(None, view=box_view(0.055, 0.055, 0.09, disc=True)))
    assert ObjectFrame.from_model(mug).circle
    assert centred_with_neighbours(frame, model, [ObjectFrame.from_model(m) for m in (_model(frames[1]), mug)]).views == 2


def test_a_noisy_second_look_follows_a_turn_a_fit_from_no_turn_stalls_on(monkeypatch):
    """The ring moved (8, 4) mm and turned 15 deg under the approach; a finger hides one wall at
    the second look. With every point 1.5 mm off (a noisy camera), the registration from no turn
    stalls short of it (the top face's points slide along each other); from the frames' turn it
    follows the ring."""
    view = box_view(**RING, yaw_deg=35.0, center=(0.008, 0.004), camera_xy=(0.0, 0.0))
    cut = replace(view, mask=view.mask & (np.arange(view.mask.shape[1]) >= 70)[None])
    stalled, followed = [], []
    for seed in range(6):  # six noise draws
        rng = np.random.default_rng(seed)
        look = dict(frame=ObjectFrame.from_model(_noisy(box_view(**RING, yaw_deg=20.0, camera_height=0.45), rng)),
                    whole=True)
        now = _noisy(cut, rng, complete=False)
        for flag, out in ((False, stalled), (True, followed)):
            monkeypatch.setattr(look_again, "REPAIRED_TURN_START", flag)
            shift, turn, how = look_again.object_move(look, now)
            assert how == "registered"
            out.append((turn, 1000 * np.linalg.norm(shift - np.array([0.008, 0.004]))))
    assert all(turn < 8.0 for turn, _ in stalled)  # 15 deg read as 1-7, the shift 3-4 mm short
    assert sum(abs(turn - 15.0) < 2.5 and mm < 1.5 for turn, mm in followed) >= 5  # one draw's fit from 15 deg is refused


def test_a_mugs_rim_one_noisy_frame_lost_is_voted_back_by_its_neighbours():
    """o_t(g)-W loses 90 deg of a mug's rim (a shiny glaze) and reads it as elongated; the two
    frames before it see the rim and the handle, and outvote it. A ring that no frame reads as
    round keeps its frame, and so does a mug whose neighbours show it elsewhere (it moved)."""
    mug = box_view(0.055, 0.055, 0.09, disc=True, handle=0.02)
    h, w = mug.mask.shape
    yy, xx = np.mgrid[0:h, 0:w]
    deg = np.degrees(np.arctan2(-(yy - h / 2), xx - w / 2))
    dropout = (np.abs((deg - 200 + 180) % 360 - 180) < 45) & (np.hypot(yy - h / 2, xx - w / 2) > 0.8 * 0.0275 * 220 / 0.26)
    lost = _model(_shot(None, view=replace(mug, mask=mug.mask & ~dropout)))
    frame = ObjectFrame.from_model(lost)
    assert lost.robust and not frame.circle  # read as elongated: the task's yaw would be judged off its rectangle
    frames = {1: _shot(None, view=mug), 2: _shot(None, view=mug)}
    voted = voted_frame(frames.get, frame, lost, TARGET, np.array([1]), np.eye(4))
    assert voted.circle and voted.polarity and voted.period_deg == 180.0 and voted.views == 2  # the neighbours' two rims
    assert voted.major @ np.array([1.0, 0.0]) > 0.99 and np.linalg.norm(voted.center) < 0.002  # the handle toward +x
    frames[2] = _shot(None, view=box_view(0.055, 0.055, 0.09, disc=True, handle=0.02, center=(0.03, 0.0)))
    assert voted_frame(frames.get, frame, lost, TARGET, np.array([1]), np.eye(4)) is frame  # moved: two frames, no vote
    ring = _model(_shot((0.0, 0.0)))
    ring_frame = ObjectFrame.from_model(ring)
    ring_frames = {1: _shot((0.0005, 0.0)), 2: _shot((-0.0005, 0.0))}
    assert voted_frame(ring_frames.get, ring_frame, ring, TARGET, np.array([1]), np.eye(4)) is ring_frame


def test_exact_views_never_render_the_extra_frames():
    """The vote and the pooling are for noisy views: on exact ones look_back renders only its own
    steps back and never calls ``extra``."""
    exact = lambda center: replace(_shot(center), measured=None)  # noqa: E731
    model = _model(exact((0.0, 0.0)))
    assert not model.robust

    def extra(k):
        raise AssertionError(f"an extra frame ({k} steps back) rendered for an exact view")

    frame, k = look_back(lambda k: exact((0.0, 0.0)), TARGET, np.array([1]), np.eye(4), model, extra=extra)
    assert k is None and not frame.circle  # whole already: o_t(g)-W's own frame


def test_a_handle_o_t_g_w_sees_stands_on_a_tie_among_the_rims():
    """o_t(g)-W sees the mug's rim and handle; one neighbour fits the rim but loses the handle,
    the third frame no rim at all. One rim against one is no majority: o_t(g)-W's handle stands
    (the first version of the vote dropped it, and the mug was taken for a plain cup)."""
    mug = box_view(0.055, 0.055, 0.09, disc=True, handle=0.02)
    seen = _model(_shot(None, view=mug))
    frame = ObjectFrame.from_model(seen)
    assert seen.robust and frame.circle and frame.polarity
    frames = {1: _shot(None, view=box_view(0.055, 0.055, 0.09, disc=True)),  # a rim, no handle
              2: _shot(None, view=box_view(0.1, 0.058, 0.09))}  # no rim: a blob about mug and handle
    assert ObjectFrame.from_model(_model(frames[1])).circle and not ObjectFrame.from_model(_model(frames[1])).polarity
    assert not ObjectFrame.from_model(_model(frames[2])).circle
    assert voted_frame(frames.get, frame, seen, TARGET, np.array([1]), np.eye(4)) is frame
    frames[2] = frames[1]  # two rims without a handle against one with: the majority holds
    voted = voted_frame(frames.get, frame, seen, TARGET, np.array([1]), np.eye(4))
    assert voted.circle and not voted.polarity



def test_a_still_object_seen_whole_twice_is_registered_not_read_off_its_two_frames(monkeypatch):
    """A charger stood still, but at the second look a stereo shadow took a 6 mm strip off one of
    its long sides: the two frames' centres differ by 3 mm, a move the re-grasp would follow.
    Registered onto the first look's points, it has not moved."""
    box = dict(length=0.06, width=0.03, height=0.02, yaw_deg=20.0)
    before = replace(ObjectModel.from_view(box_view(**box)), robust=True, complete=True)
    view = box_view(**box)
    h, w = view.mask.shape
    minor = np.array([-np.sin(np.radians(20.0)), np.cos(np.radians(20.0))])
    yy, xx = np.mgrid[0:h, 0:w]
    # the image's y runs toward world -y (box_view's camera): the strip on the side toward +minor
    t = ((xx + 0.5 - w / 2) * minor[0] - (yy + 0.5 - h / 2) * minor[1]) * 0.33 / 220.0
    now = replace(ObjectModel.from_view(replace(view, mask=view.mask & (t < 0.015 - 0.006))), robust=True, complete=True)
    look = dict(frame=ObjectFrame.from_model(before), whole=True)
    monkeypatch.setattr(look_again, "REPAIRED_REGISTER_WHOLE", False)
    shift, turn, how = look_again.object_move(look, now)
    assert how == "frames" and 0.0025 < np.linalg.norm(shift) < 0.0035  # half the strip: a move that is not there
    monkeypatch.setattr(look_again, "REPAIRED_REGISTER_WHOLE", True)
    shift, turn, how = look_again.object_move(look, now)
    assert how == "registered: both whole" and np.linalg.norm(shift) < 0.001 and abs(turn) < 1.0


def test_a_long_push_seen_whole_twice_is_registered_from_the_frames_centres(monkeypatch):
    """A charger pushed 21 mm by the approach, seen whole by both noisy looks: registered from no
    move, the filled top faces slide along each other and the fit stalls about halfway; started
    from the shift between the two frames' centres, it lands within 1.5 mm of the push."""
    box = dict(length=0.06, width=0.03, height=0.02, camera_xy=(0.0, 0.0))

    push = np.array([0.02, 0.007])
    errors = {False: [], True: []}
    for seed in range(5):
        rng = np.random.default_rng(seed)
        look = dict(frame=ObjectFrame.from_model(_noisy(box_view(**box, yaw_deg=20.0), rng)), whole=True)
        now = _noisy(box_view(**box, yaw_deg=18.0, center=tuple(push)), rng)
        for flag in errors:
            monkeypatch.setattr(look_again, "REPAIRED_START_AT_CENTRES", flag)
            shift, _, how = look_again.object_move(look, now)
            errors[flag].append(1000 * np.linalg.norm(shift - push) if how == "registered: both whole" else np.nan)
    assert np.nanmin(errors[False]) > 5.0  # stalled 9-13 mm short
    assert max(errors[True]) < 1.5
