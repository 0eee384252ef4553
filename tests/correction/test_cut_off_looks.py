"""A ring cut off by a finger at o_t(g)-W under imperfect sensing: the earlier view that sees it
whole, from higher up with coarser pixels, is taken although its noisy outline reads it a few
millimetres smaller than the part (``wide_view.cover_tolerance``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ms_graspcorrect.cameras import CameraFrame
from ms_graspcorrect.correction import wide_view
from ms_graspcorrect.correction.object_frame import ObjectFrame
from ms_graspcorrect.correction.stability import ObjectModel
from ms_graspcorrect.correction.wide_view import COVER_TOLERANCE, cover_tolerance, covers, look_back

from .synthetic_view import box_view

RING = dict(length=0.055, width=0.055, height=0.02, hole=0.0286)


def _ring_frame(extents) -> ObjectFrame:
    ring = ObjectFrame.from_model(ObjectModel.from_view(box_view(**RING)))
    return replace(ring, extents=np.asarray(extents, dtype=np.float64))


def test_a_whole_view_from_higher_up_may_read_a_pixel_a_side_smaller_than_the_part():
    """InsertPeg-v2 seed 9002 (round 12, realistic): the ring seen whole 20 steps back (3.6 mm a
    pixel) read 53.3 x 51.7 mm, the cut-off part at o_t(g)-W 58.4 x 57.7 (the ring is 55 mm). The
    fixed 4 mm refused it; a pixel more a side of the earlier view takes it. A rim's crescent seen
    from higher up (PlaceCups-v1: 48 x 22 mm against 52) stays refused at such pixels."""
    whole, part = _ring_frame([0.0533, 0.0517]), _ring_frame([0.0584, 0.0577])
    assert not covers(whole, part, COVER_TOLERANCE)
    assert covers(whole, part, cover_tolerance(0.0036))
    assert not covers(whole, part, cover_tolerance(0.0005))  # seen as close as o_t(g)-W: no more slack
    mug, crescent = _ring_frame([0.052, 0.052]), _ring_frame([0.048, 0.022])
    assert not covers(crescent, mug, cover_tolerance(0.0036))


def _shot(view) -> CameraFrame:
    """A repaired frame (depth measured everywhere) of ``view``, the target's id 3."""
    seg = np.where(view.mask, 3, 0).astype(np.int32)
    return CameraFrame(view.rgb[None], view.depth[None], seg[None], view.intrinsic[None], view.extrinsic[None],
                       np.eye(4, dtype=np.float32)[None], measured=(view.depth > 0)[None])


def test_the_views_back_carry_the_span_of_their_pixels_at_the_object():
    """Each earlier frame comes with how much of the table one of its pixels spans at the object
    (its median depth over the focal length): what the cover tolerance is scaled by."""
    view = box_view(**RING, camera_height=0.45)
    (step, wide, pixel), = wide_view._views_back(lambda k: _shot(view), [20], ObjectModel.from_view(view), 3,
                                                 np.array([1]), np.eye(4), 12, 0.9)
    assert step == 20 and wide.complete and wide.robust
    assert pixel == pytest.approx((0.45 - 0.02) / 220.0, rel=1e-3)  # 2 mm a pixel, 43 cm down


def test_a_cut_off_ring_takes_its_frame_from_a_whole_view_that_reads_it_smaller(monkeypatch):
    """o_t(g)-W (a finger over a third of the 55 mm ring, 21 cm below the camera) is cut off; 10
    steps back the camera, 55 cm up (2.4 mm a pixel), saw the ring whole but its noisy outline
    read it 50 mm. With the fixed 4 mm that view is refused and the cut-off frame stays the frame
    (no step); a pixel a side of the earlier view more, it is the frame."""
    near = box_view(**RING, camera_height=0.23)
    cut = near.mask.copy()
    cols = np.nonzero(near.mask.any(0))[0]
    cut[:, : cols.min() + (cols.max() - cols.min()) // 3] = False
    finger = near.mask & ~cut
    depth = np.where(finger, near.depth - 0.05, near.depth).astype(np.float32)
    part = replace(ObjectModel.from_view(replace(near, mask=cut, depth=depth), occluder=finger), robust=True)
    assert not part.complete
    earlier = {10: _shot(box_view(**dict(RING, length=0.05, width=0.05), camera_height=0.55))}
    monkeypatch.setattr(wide_view, "cover_tolerance", lambda pixel: COVER_TOLERANCE)
    frame, k = look_back(earlier.get, 3, np.array([1]), np.eye(4), part)
    assert k is None and not frame.measurable
    monkeypatch.undo()
    frame, k = look_back(earlier.get, 3, np.array([1]), np.eye(4), part)
    assert k == 10 and frame.measurable
    assert np.linalg.norm(frame.center) < 0.001  # the ring's centre, where the part's is 9 mm off
