"""An earlier frame that shows the whole object, for the object's frame (centre, axes, polarity).

o_t(g)-W is taken with the hand close above the object. There a peg longer than the view runs out
of the image and a ring's near wall is behind a finger: on such a cut-off view the object's centre
is not the centre of what is seen, and the grasp prior could check only the grasp's yaw. Its
offsets went unchecked, so a correction could land anywhere along a peg (the detector's grasp, at
the middle of the visible part, lay 57-71 mm from PegInsertionSide-v1's policy grasps).

The same hand camera saw more of the scene earlier in the approach, from higher up. When the
target's mask on o_t(g)-W is cut off, :func:`whole_view_frame` looks back through earlier frames
(``steps`` further back, nearest first) for one in which the target is seen whole and which agrees
with o_t(g)-W (the object did not move in between: o_t(g)-W's points project into its mask), and
fits the object's frame there. The stability model still scores the grasp on o_t(g)-W (closer, in
finer detail); only the frame comes from the whole view. Everything is rendered from real frames
of the episode (snapshots the hook keeps anyway); nothing is read from the simulator's poses.

On noisy (repaired) views one frame's reading is not trusted alone: whether the object is a round
body with a rim and a handle is voted on by o_t(g)-W and the two frames before it
(:func:`voted_frame`), and a whole view's centre is the mean over it and the two frames before it
that see the object whole too (:func:`pooled` for an earlier whole view, :func:`centred_with_neighbours`
where o_t(g)-W itself sees the object whole).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

import cv2
import numpy as np

from ms_graspcorrect.detection.geometry import ObjectView

from .object_frame import ObjectFrame, own_ends
from .stability import ObjectModel

#: How much further back than W the hook looks for a whole view (steps, nearest first).
WIDE_STEPS = (10, 20, 30)


def agreement(model: ObjectModel, view: ObjectView, dilate_px: int = 2, min_shared: float = 0.2) -> float:
    """Share of ``model``'s points (seen in another frame) that project into ``view``'s mask
    (dilated by ``dilate_px``), among those that fall inside ``view``'s image: 1.0 when the object
    has not moved between the two frames. 0.0 when fewer than ``min_shared`` of them fall inside
    (the two views share too little to tell)."""
    r, t = view.extrinsic[:, :3], view.extrinsic[:, 3]
    cam = model.points @ r.T + t
    front = cam[:, 2] > 1e-4
    if not front.any():
        return 0.0
    uv = cam[front, :2] / cam[front, 2:3] @ view.intrinsic[:2, :2].T + view.intrinsic[:2, 2] - 0.5
    mask = cv2.dilate(view.mask.astype(np.uint8), np.ones((2 * dilate_px + 1,) * 2, np.uint8)).astype(bool)
    h, w = mask.shape
    px = np.round(uv).astype(int)
    inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    if inside.sum() < max(1, min_shared * len(model.points)):
        return 0.0
    return float(mask[px[inside, 1], px[inside, 0]].mean())


#: How much smaller (m) than the part o_t(g)-W saw a whole view's object may read on a repaired
#: view (its outline is a pixel or two off: about 2 px of o_t(g)-W's, 1.8 mm a pixel on a ring
#: 11 cm below the hand camera), before the earlier view's own pixels (:func:`cover_tolerance`).
COVER_TOLERANCE = 0.004


def cover_tolerance(pixel: float) -> float:
    """:data:`COVER_TOLERANCE` and a pixel more on each side of the earlier, whole view, whose
    pixel spans ``pixel`` (m) at the object: seen from higher up, a noisy outline's pixel or two
    is more than o_t(g)-W's. With the fixed 4 mm alone, InsertPeg-v2's ring seen whole 20 steps
    back (3.6 mm a pixel) read 53.3 x 51.7 mm against the cut-off part's 58.4 x 57.7 (the ring is
    55 mm square) and was refused: the frame stayed the cut-off one, which the second look cannot
    register onto, and the re-grasp went where the ring had been before the approach pushed it
    6-12 mm (16 of 144 re-grasps over two noise draws of round 12's 80 episodes, 2 of them
    successes; docs/sensing.md, item 12). A crescent of a rim (48 x 22 mm against 52, seen 2-3 mm
    a pixel) stays refused."""
    return COVER_TOLERANCE + 2 * pixel


def covers(whole: ObjectFrame, part: ObjectFrame, tolerance: float = COVER_TOLERANCE) -> bool:
    """Whether ``whole`` (a frame fitted on an earlier view that saw the object whole) is at least
    as large, along each of its sorted extents, as ``part`` (the cut-off view's): a whole object
    is not smaller than a part of it. On noisy earlier frames, seen from higher up with more depth
    noise, the layer above the fingertips can hold only a crescent of a mug's rim; that crescent,
    "whole", put PlaceCups-v1's mug 13-21 mm from where o_t(g)-W saw it (48 x 22 mm against a
    52 mm rim) and no stable grasp was found there."""
    return bool(np.all(np.sort(whole.extents)[::-1] >= np.sort(part.extents)[::-1] - tolerance))


def along_part_axes(whole: ObjectFrame, wide: ObjectModel, part: ObjectFrame) -> ObjectFrame:
    """On noisy views: ``whole`` (fitted on the earlier view ``wide``) refitted along the axes of
    ``part`` (o_t(g)-W's frame, seen closer: finer pixels, less depth noise) when both have axes
    (neither round). From higher up, a square ring's noisy outline tipped its whole frame 12-33 deg
    off its sides on 9 of 30 InsertPeg-v2 choices, where o_t(g)-W's stayed within 8 deg; the
    ring must go on within 9 deg."""
    if whole.period_deg is None or part.period_deg is None or whole.circle or part.circle:
        return whole
    return ObjectFrame.from_model(wide, axes_deg=float(np.degrees(np.arctan2(part.major[1], part.major[0]))) % 90.0)


#: On noisy views, a whole view's frame is averaged with those of the frames this many steps
#: further back that see the object whole too: each frame's noise is its own. A ring's centre
#: along its wall came 1.58 mm off the truth on average from one frame, 1.27 pooled (InsertPeg-v2,
#: 14 choices); the ring's hole clears its spoke by 1.8 mm a side.
REPAIRED_POOL_STEPS = (1, 2)


def _views_back(render: Callable[[int], object], steps, model: ObjectModel, target_id: int, robot_ids: np.ndarray,
                tcp: np.ndarray, min_pixels: int, min_agreement: float, stability=None):
    """(step, the target's model there, as :meth:`ObjectModel.before_grasp` scores a grasp at
    ``tcp``, and the span (m) of one of that frame's pixels at the object's median depth) for each
    frame ``render(step)``, ``steps`` in order, that shows at least ``min_pixels`` of it; it stops
    at a frame that is missing or into whose mask ``model``'s points do not fall
    (:func:`agreement`: the object moved)."""
    for step in steps:
        shot = render(int(step))
        if shot is None:
            return
        seg = shot.segmentation[0]
        mask = seg == target_id
        if int(mask.sum()) < min_pixels:
            continue
        view = ObjectView.from_frame(shot, mask)
        if agreement(model, view) < min_agreement:
            return
        depth = view.depth[mask & (view.depth > 0)]
        pixel = float(np.median(depth)) / float(view.intrinsic[0, 0]) if len(depth) else 0.0
        yield int(step), ObjectModel.before_grasp(view, seg, robot_ids, tcp, stability), pixel


def pooled(render: Callable[[int], object], k: int, whole: ObjectFrame, model: ObjectModel, part: ObjectFrame,
           target_id: int, robot_ids: np.ndarray, tcp: np.ndarray, min_pixels: int, min_agreement: float,
           stability=None, steps=REPAIRED_POOL_STEPS) -> ObjectFrame:
    """``whole`` (fitted on the noisy frame ``k`` steps back) with its centre the mean of its own
    and those of the frames ``steps`` further back that also see the object whole, where o_t(g)-W
    (``model``, its frame ``part``) saw it, and its points all of theirs (the second look registers
    onto them: :func:`.look_again.registered_motion`); the span of its ends follows the centre, so
    the ends stay where ``whole`` saw them."""
    centres, points = [whole.center], [whole.points]
    for _, wide, pixel in _views_back(render, [k + int(e) for e in steps], model, target_id, robot_ids, tcp, min_pixels,
                                      min_agreement, stability):
        if not wide.complete:
            continue
        other = ObjectFrame.from_model(wide)
        if other.circle != whole.circle or other.period_deg != whole.period_deg \
                or not covers(other, part, cover_tolerance(pixel)):
            continue
        other = along_part_axes(other, wide, part)
        centres.append(other.center)
        points.append(other.points)
    if len(centres) == 1:
        return whole
    return recentred(replace(whole, points=np.concatenate(points)), centres)


def recentred(frame: ObjectFrame, centres: list[np.ndarray]) -> ObjectFrame:
    """``frame`` with its centre the mean of ``centres`` (its own first), its ``views`` their
    number; the span of its ends moves with the centre, so the ends stay where ``frame`` saw them."""
    center = np.mean(centres, 0)
    moved = float((center - frame.center) @ frame.major) if frame.period_deg == 180.0 else 0.0
    return replace(frame, center=center, span=(frame.span[0] - moved, frame.span[1] - moved), views=len(centres))


def centred_with_neighbours(frame: ObjectFrame, model: ObjectModel, neighbours: list[ObjectFrame]) -> ObjectFrame:
    """On noisy views where o_t(g)-W sees the object whole (``model``, its frame ``frame``): its
    centre the mean of its own and those of ``neighbours`` (the frames the vote read, one and two
    steps before it, where the object lay still, as fitted) that see the object whole too, as the same kind
    of outline (a rim, or not). Only the centre moves (the ends with it): the axes, symmetry,
    extents and points stay o_t(g)-W's, seen closest. The neighbours need not read the same
    symmetry (a near-square's noisy outline reads 90 or 180 deg from frame to frame, and its
    centre does not depend on that) nor be as large (a frame whose mask bled is the larger one)."""
    if not (model.robust and model.complete):
        return frame
    centres = [frame.center] + [f.center for f in neighbours if f.whole and f.circle == frame.circle]
    return frame if len(centres) == 1 else recentred(frame, centres)


#: On noisy views, whether the object's outline runs on a rim, and whether a handle stands off it,
#: is read on o_t(g)-W and on the frames this many steps further back, and the majority holds.
#: On PlaceCups-v2 a mug whose rim one noisy frame lost was read as elongated: the task's yaw
#: was then judged from its rectangle's axis, and re-grasps were turned 28-30 deg off.
REPAIRED_VOTE_STEPS = (1, 2)


def voted_frame(render: Callable[[int], object], frame: ObjectFrame, model: ObjectModel, target_id: int,
                robot_ids: np.ndarray, tcp: np.ndarray, min_pixels: int = 12, min_agreement: float = 0.9,
                stability=None, steps=REPAIRED_VOTE_STEPS) -> ObjectFrame:
    """On noisy views: ``frame`` (o_t(g)-W's, fitted on ``model``), or, where the frames ``steps``
    further back that see the object where it was (:func:`agreement`) outvote it, a round body's:
    a rim when most of the frames fit one (centred on their rims' mean), with a handle when most
    of those see one pointing the same way (within 45 deg; its direction their handles' mean).
    ``frame`` itself (the same object) when fewer than three frames can vote or the vote agrees
    with it; a rim is never voted away."""
    return vote(frame, neighbour_frames(render, model, target_id, robot_ids, tcp, min_pixels, min_agreement, stability, steps))


def neighbour_frames(render: Callable[[int], object], model: ObjectModel, target_id: int, robot_ids: np.ndarray,
                     tcp: np.ndarray, min_pixels: int = 12, min_agreement: float = 0.9, stability=None,
                     steps=REPAIRED_VOTE_STEPS) -> list[ObjectFrame]:
    """The frames ``steps`` before o_t(g)-W (``model``) that see the object where it was, as
    fitted: what :func:`vote` and :func:`centred_with_neighbours` read."""
    return [ObjectFrame.from_model(m) for _, m, _ in _views_back(render, steps, model, target_id, robot_ids, tcp,
                                                                 min_pixels, min_agreement, stability)]


def vote(frame: ObjectFrame, neighbours: list[ObjectFrame]) -> ObjectFrame:
    """:func:`voted_frame`'s vote of o_t(g)-W's ``frame`` and the frames fitted before it."""
    frames = [frame] + neighbours
    rims = [f for f in frames if f.circle]
    if len(frames) < 3 or 2 * len(rims) <= len(frames):
        return frame
    handles = [f for f in rims if f.polarity]
    if handles:  # the handles that point the same way (within 45 deg) as o_t(g)-W's, else as the first's
        ref = frame if any(f is frame for f in handles) else handles[0]
        handles = [f for f in handles if float(f.major @ ref.major) >= np.cos(np.radians(45.0))]
    # o_t(g)-W's own reading of the handle stands unless a strict majority of the rims reads otherwise
    has_handle = 2 * len(handles) > len(rims) or (2 * len(handles) == len(rims) and frame.circle and frame.polarity)
    if frame.circle and frame.polarity == has_handle:
        return frame
    base = frame if frame.circle else rims[0]
    major, period = base.major, None
    if has_handle:
        mean = np.mean([f.major for f in handles], 0)
        major, period = mean / max(float(np.linalg.norm(mean)), 1e-9), 180.0
    return replace(base, center=np.mean([f.center for f in rims], 0), major=major, period_deg=period,
                   polarity=has_handle, ends=(False, False), span=(0.0, 0.0), views=len(rims))


def _sides(model: ObjectModel, center: np.ndarray, axis: np.ndarray, width: float):
    """(lo, hi, lo_own, hi_own): the model's extent along ``axis`` from ``center`` and whether each
    end is the object's own (:func:`.object_frame.own_ends`, for an object ``width`` wide)."""
    t = (model.points[:, :2] - center) @ axis
    return (float(t.min()), float(t.max()), *own_ends(model, t, reach=max(0.004, width / 2)))


def extend_frame(frame: ObjectFrame, model: ObjectModel, others: list[ObjectModel]) -> ObjectFrame:
    """``frame`` (fitted on ``model``, o_t(g)-W) with the ends of its long axis taken from the
    nearest of ``model`` and ``others`` (earlier frames, nearest first) that shows each as the
    object's own. With both ends found the frame is :attr:`~ObjectFrame.whole` along its length:
    its centre is then between them."""
    a = frame.major
    sides = [_sides(m, frame.center, a, frame.extents[1]) for m in [model, *others]]
    lo = next((s[0] for s in sides if s[2]), None)
    hi = next((s[1] for s in sides if s[3]), None)
    points = np.concatenate([m.points[:, :2] for m in [model, *others]]).astype(np.float64)
    ends = (lo is not None, hi is not None)
    lo = sides[0][0] if lo is None else lo
    hi = sides[0][1] if hi is None else hi
    center, span = frame.center, (lo, hi)
    if all(ends):
        center = frame.center + a * (lo + hi) / 2
        span = ((lo - hi) / 2, (hi - lo) / 2)
    extents = np.array([max(hi - lo, frame.extents[0]), frame.extents[1]])
    return replace(frame, center=center, extents=extents, points=points, ends=ends, span=span,
                   whole=frame.whole or all(ends))


def look_back(render: Callable[[int], object], target_id: int, robot_ids: np.ndarray, tcp: np.ndarray,
              model: ObjectModel, steps=WIDE_STEPS, min_pixels: int = 12,
              min_agreement: float = 0.9, stability=None,
              extra: Callable[[int], object] | None = None) -> tuple[ObjectFrame, int | None]:
    """The object's frame for a grasp scored on ``model`` (o_t(g)-W), and how many steps further
    back the frame it came from was (``None``: o_t(g)-W alone).

    When o_t(g)-W cuts the object off, earlier frames of the hand camera are rendered, nearest
    first (``render(k)``: the one-env :class:`~ms_graspcorrect.cameras.CameraFrame` ``k`` steps
    before o_t(g)-W, or ``None`` where no snapshot reaches back that far):

    - one that sees the whole object gives the frame;
    - for an elongated object whose two ends differ (a peg's coloured head), each end of its
      long axis is taken from the nearest frame that shows it as the object's own
      (:func:`extend_frame`); with both found the frame is whole along the object's length.

    A frame into whose mask o_t(g)-W's points do not fall (``min_agreement``) shows the object
    elsewhere: it moved, and the search stops there. On noisy views the frames voted on or pooled
    with (:func:`voted_frame`, :func:`pooled`) are rendered by ``extra`` (default ``render``; the
    hook's draws its noise aside, so the frames it renders anyway keep theirs); where o_t(g)-W
    sees the object whole, the frames the vote read also pool its centre
    (:func:`centred_with_neighbours`)."""
    extra = extra or render
    frame, neighbours = ObjectFrame.from_model(model), []
    if model.robust:  # the frames one and two steps before o_t(g)-W vote, and pool a whole view's centre
        neighbours = neighbour_frames(extra, model, target_id, robot_ids, tcp, min_pixels, min_agreement, stability)
        voted = vote(frame, neighbours)
        if voted is not frame:
            return voted, None
    if model.complete:
        return centred_with_neighbours(frame, model, neighbours), None
    elongated = frame.period_deg == 180.0 and frame.polarity and not frame.circle
    others, used = [], None
    for k, wide, pixel in _views_back(render, steps, model, target_id, robot_ids, tcp, min_pixels, min_agreement, stability):
        if wide.complete:
            whole = ObjectFrame.from_model(wide)
            if not wide.robust:
                return whole, int(k)
            if covers(whole, frame, cover_tolerance(pixel)) and whole.circle == frame.circle:
                return pooled(extra, int(k), along_part_axes(whole, wide, frame), model, frame, target_id, robot_ids,
                              tcp, min_pixels, min_agreement, stability), int(k)
            # A noisy view's "whole" object smaller than the part o_t(g)-W saw is not whole; nor is
            # one read as another kind (a mug whose rim o_t(g)-W fits, read as elongated from higher up).
            continue
        if elongated:
            others.append(wide)
            used = int(k)
            if all(extend_frame(frame, model, others).ends):
                break
    if elongated:
        extended = extend_frame(frame, model, others)
        return extended, (used if any(extended.ends) and others else None)
    return frame, None
