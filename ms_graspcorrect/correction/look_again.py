"""The second look: once the hand has backed off, see the object again and follow it if it moved.

The corrected grasp is chosen on o_t(g)-W, but a policy's own approach can push the object before
its jaws close (7-80 mm on StackCups-v1's development seeds), and a finger pressed on a rim tilts
it. With the hand backed off and held open (``CorrectionConfig.release_steps``), the hand camera
renders the object again; when both views show the whole object (or its rim), the object's move
between its two frames (:class:`~.grasp_prior.ObjectFrame`: the centre's shift and, for a
non-round object, the smallest turn its symmetry allows) carries the corrected grasp along, and
the rest of the re-grasp is planned again from where the hand is. When the grasp was chosen on a
whole frame but the hand's view now sees a part of the object (a finger over a ring's wall), what
it sees is registered onto the whole frame's points (2-D ICP, :func:`registered_motion`) instead.
"""

from __future__ import annotations

import numpy as np

from ms_graspcorrect.cameras import capture
from ms_graspcorrect.detection.geometry import ObjectView
from ms_graspcorrect.grasp_moment import HAND_CAMERA, robot_segmentation_ids

from .execution import plan_regrasp
from .grasp_prior import ObjectFrame
from .stability import ObjectModel


def follow_object(env, ik, config, b: int, look: dict, see=None):
    """(record, plan or ``None``, corrected pose or ``None``) for env ``b``: the record says whether
    the object was seen, how far it moved (``shift_mm``, ``turn_deg``) and whether the grasp
    followed it; the plan (T, 8) replaces the rest of the correction's when it did.

    ``look``: what the correction knew: the object's ``frame`` (on o_t(g)-W, or an earlier frame
    that saw it whole: :mod:`.wide_view`) and whether that frame was ``whole``, the ``corrected`` pose, the policy's ``tcp``, the ``target_id`` and the ``grip``
    (opening and closing commands). ``see``: what the hook's camera makes of a frame
    (:meth:`.seeing.HookEyes.see`; default: the frame as rendered)."""
    c = config
    frame = capture(env, [HAND_CAMERA])[HAND_CAMERA][b]
    frame = frame if see is None else see(frame)
    mask = frame.segmentation[0] == look["target_id"]
    rec = dict(seen=bool(mask.sum() >= c.min_pixels), followed=False)
    if not rec["seen"]:
        return rec, None, None
    model = ObjectModel.before_grasp(ObjectView.from_frame(frame, mask), frame.segmentation[0],
                                     robot_segmentation_ids(env), look["tcp"], c.stability)
    move = object_move(look, model)
    if move is None:
        return rec, None, None
    shift, turn, how = move
    if how != "frames":
        rec["registered"] = True
        if how == "registered: frames differ":
            rec["frames_differ"] = True
        if how == "registered: both whole":
            rec["both_whole"] = True
    distance = float(np.linalg.norm(shift))
    rec.update(shift_mm=round(distance * 1000, 2), turn_deg=round(turn, 2))
    moved = distance > c.look_again_shift or abs(turn) > c.look_again_turn_deg
    if not (moved and distance <= c.max_shift):
        return rec, None, None
    corrected = moved_with(look["corrected"], look["frame"].center, shift, turn)
    try:
        plan, _ = plan_regrasp(env, ik, b, look["tcp"], corrected, *look["grip"], c.back_off, c.descend_steps,
                               c.settle_steps, c.close_steps, retreat=False)
    except ValueError as e:  # unreachable where the object went: carry on as planned
        rec["error"] = str(e)
        return rec, None, None
    rec["followed"] = True
    return rec, plan, corrected


def object_move(look: dict, model: ObjectModel) -> tuple[np.ndarray, float, str] | None:
    """(shift (2,) of the frame's centre, turn deg, how) of the object from ``look["frame"]`` to
    what ``model`` sees now, or ``None`` when it cannot be measured. ``how``: ``"frames"`` (both
    views show the whole object, or its rim: their frames compared), ``"registered"`` (a part seen
    now, registered onto the points seen whole: :func:`registered_motion`), ``"registered: both
    whole"`` (on repaired views of an object with axes: :data:`REPAIRED_REGISTER_WHOLE`) or ``"registered: frames
    differ"`` (on noisy views, a mug's rim found in one look and lost in the other: a rim's centre
    against a rectangle's about rim and handle, and the handle's side read from the shading,
    measured moves of 3-12 mm and turns of 150 deg where the mug stood still, PlaceCups-v2: 4 of 17
    second looks)."""
    before, now = look["frame"], ObjectFrame.from_model(model)
    whole = (model.complete or now.measurable) and (look["whole"] or before.measurable)
    differ = whole and model.robust and before.circle != now.circle
    both_whole = whole and not differ
    axes = not (before.circle or now.circle) and before.period_deg is not None and now.period_deg is not None
    register_whole = model.robust and REPAIRED_REGISTER_WHOLE and axes
    if both_whole and not register_whole:
        return (*object_motion(before, now), "frames")
    fit = dict(max_rms=REPAIRED_MAX_RMS, min_inliers=REPAIRED_MIN_INLIERS) if model.robust else {}
    if model.robust and REPAIRED_TURN_START and axes:
        # The turn of the axes, ends not told apart (a noisy frame can flip a charger's polarity:
        # a start 180 deg round passed the fit and carried its re-grasp round), when it is small.
        turn = object_motion(before, now, ends=False)[1]
        if abs(turn) <= REPAIRED_MAX_START_DEG:
            fit["turn_hint"] = turn
    if both_whole and "turn_hint" in fit and REPAIRED_START_AT_CENTRES:
        fit["center_hint"] = now.center
    moved = registered_motion(before, model, **fit) if (look["whole"] or before.measurable) else None
    if both_whole:  # registered on a repaired view: the frames where it does not fit
        return (*object_motion(before, now), "frames") if moved is None else (*moved, "registered: both whole")
    return None if moved is None else (*moved, "registered: frames differ" if differ else "registered")


#: On repaired views (both looks through a noisy camera, the earlier one from higher up), the
#: registration's fit may be looser: rms up to 4 mm with 70 % of the points within 4 mm (exact
#: views: 2.5 mm and 85 %). On InsertPeg-v2 a ring's registration on noisy views failed in 8 of 27
#: second looks (rms 2.6-5.5 mm), and 7 of those 8 episodes failed (docs/sensing.md, item 6).
REPAIRED_MAX_RMS = 0.004
REPAIRED_MIN_INLIERS = 0.7
#: On repaired views of an object with axes (not round, no rim), the registration is run again
#: from the turn between the two looks' frames. From no turn, a noisy ring's fit stalled short of
#: its turn (the top face's points slide along each other: 7.4 deg read as 5.2, 11.2 as 4.8); from
#: the frames' turn (itself up to 7.6 deg off) it came within 2.9 deg of the truth on 28 second
#: looks of InsertPeg-v2 (mean 1.1 deg, against 2.4 from no turn) and the grasp point within
#: 1.3 mm (1.7) of where the ring took it.
REPAIRED_TURN_START = True
#: On repaired views of an object with axes seen whole by both looks, its move is registered too
#: (from the frames' turn), the frames compared only where the fit is refused: each noisy frame's
#: centre is off by 1-3 mm, and a still charger's two frames read a move of 3-7 mm
#: (PlugCharger-v1 seed 2009), which the re-grasp followed.
REPAIRED_REGISTER_WHOLE = True
#: ... and, there, from the shift between the two frames' centres too, the fit of lower rms taken,
#: not only from the first fit's (from no move): on filled top faces that fit stalls short of a
#: long push (a charger pushed 22 mm, PlugCharger-v1 seed 2005, read 18.9 mm, and its re-grasp
#: missed). It cost a held-out episode (seed 3006, docs/results.md).
REPAIRED_START_AT_CENTRES = True
#: ... from a turn of at most this (deg): an object the approach pushes turns a few degrees (the
#: ring up to 11), and the frames' turn was up to 7.6 deg off.
REPAIRED_MAX_START_DEG = 30.0


def register_2d(src: np.ndarray, dst: np.ndarray, iterations: int = 30, inlier: float = 0.004,
                start: tuple[np.ndarray, np.ndarray] | None = None):
    """Rigid 2-D ICP: (R (2, 2), t (2,), rms, inlier share) with ``R @ src + t`` onto ``dst``
    (nearest neighbours with SciPy's cKDTree, Kabsch on the pairs within ``inlier`` m), from
    ``start`` (R, t; default: none)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(dst)
    r, t = (np.eye(2), np.zeros(2)) if start is None else (np.asarray(start[0], float), np.asarray(start[1], float))
    for _ in range(iterations):
        moved = src @ r.T + t
        d, j = tree.query(moved)
        keep = d <= max(inlier, float(np.percentile(d, 80)))
        a, b = src[keep], dst[j[keep]]
        ca, cb = a.mean(0), b.mean(0)
        u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
        rot = (u @ vt).T
        if np.linalg.det(rot) < 0:
            vt[-1] *= -1
            rot = (u @ vt).T
        r, t = rot, cb - rot @ ca
    d, _ = tree.query(src @ r.T + t)
    return r, t, float(np.sqrt(np.mean(d ** 2))), float(np.mean(d <= inlier))


def registered_motion(before, model: ObjectModel, max_rms: float = 0.0025, min_inliers: float = 0.85,
                      turn_hint: float | None = None, center_hint=None) -> tuple[np.ndarray, float] | None:
    """The object's move (shift of ``before.center`` (2,), turn deg) from its whole frame
    ``before`` (:class:`~.object_frame.ObjectFrame`, with its points) to a view ``model`` that
    sees a part of it: what is seen now, registered onto the points seen then (2-D ICP); ``None``
    when it does not fit (rms over ``max_rms`` or under ``min_inliers`` of the points within 4 mm).
    A ring's near wall hidden by a finger at the second look left 10 of 15 re-grasps on
    InsertPeg-v2's development seeds following nothing, where the ring had moved 6-12 mm.

    ``turn_hint`` (deg; on noisy views, the turn between the two frames' axes): the fit is run
    again from that turn, holding where the first fit put what is seen now, and that fit is taken
    when it passes (see :data:`REPAIRED_TURN_START`); with ``center_hint`` (the object's centre
    now, from a frame that sees it whole) it is also run from the two centres' shift, and the
    fit of lower rms of the two is the one tested (:data:`REPAIRED_START_AT_CENTRES`)."""
    if before.points is None or len(model.points) < 20:
        return None
    # now -> then, inverted: then -> now, ``p -> r p + t``
    src, dst = model.points[:, :2].astype(np.float64), np.asarray(before.points, dtype=np.float64)
    r, t, rms, share = register_2d(src, dst)
    if turn_hint is not None:
        r0 = _rotation_2d(-turn_hint)
        mid = src.mean(0)
        starts = [r @ mid + t - r0 @ mid]
        if center_hint is not None:
            starts.append(np.asarray(before.center, np.float64) - r0 @ np.asarray(center_hint, np.float64))
        fits = [register_2d(src, dst, start=(r0, t0)) for t0 in starts]
        r2, t2, rms2, share2 = min(fits, key=lambda f: f[2])
        if rms2 <= max_rms and share2 >= min_inliers:
            r, t, rms, share = r2, t2, rms2, share2
    if rms > max_rms or share < min_inliers:
        return None
    r_inv, t_inv = r.T, -r.T @ t
    c = np.asarray(before.center, dtype=np.float64)
    shift = r_inv @ c + t_inv - c
    return shift, float(np.degrees(np.arctan2(r_inv[1, 0], r_inv[0, 0])))


def object_motion(before, after, ends: bool = True) -> tuple[np.ndarray, float]:
    """The object's move in the horizontal plane between two of its frames
    (:class:`~.grasp_prior.ObjectFrame`): (translation of its centre (2,), turn in deg about the
    vertical, the smallest its symmetry allows; 0 for a round object). ``ends=False``: the turn of
    the axes alone, the ends of a polar object not told apart."""
    shift = np.asarray(after.center, dtype=np.float64) - np.asarray(before.center, dtype=np.float64)
    if before.period_deg is None or after.period_deg is None:
        return shift, 0.0
    polar = ends and before.polarity and after.polarity
    period = 360.0 if polar else min(before.period_deg, after.period_deg)
    turn = np.degrees(np.arctan2(after.major[1], after.major[0]) - np.arctan2(before.major[1], before.major[0]))
    return shift, float(np.mod(turn + period / 2, period) - period / 2)


def moved_with(pose: np.ndarray, before_center: np.ndarray, shift: np.ndarray, turn_deg_: float) -> np.ndarray:
    """``pose`` (4, 4) carried along with an object that turned by ``turn_deg_`` about the vertical
    through ``before_center`` and then shifted by ``shift`` (xy)."""
    rz = np.eye(4)
    rz[:2, :2] = _rotation_2d(turn_deg_)
    move = np.eye(4)
    move[:2, 3] = np.asarray(before_center) + np.asarray(shift)
    back = np.eye(4)
    back[:2, 3] = -np.asarray(before_center)
    return move @ rz @ back @ pose


def _rotation_2d(deg: float) -> np.ndarray:
    """(2, 2) the rotation by ``deg`` (counter-clockwise)."""
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
