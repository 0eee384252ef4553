"""The second look: once the hand has backed off, see the object again and follow it if it moved.

The corrected grasp is chosen on o_t(g)-W, but a policy's own approach can push the object before
its jaws close (7-80 mm on StackCups-v1's development seeds), and a finger pressed on a rim tilts
it. With the hand backed off and held open (``CorrectionConfig.release_steps``), the hand camera
renders the object again; when both views show the whole object (or its rim), the object's move
between its two frames (:class:`~.grasp_prior.ObjectFrame`: the centre's shift and, for a
non-round object, the smallest turn its symmetry allows) carries the corrected grasp along, and
the rest of the re-grasp is planned again from where the hand is.
"""

from __future__ import annotations

import numpy as np

from ms_graspcorrect.cameras import capture
from ms_graspcorrect.detection.geometry import ObjectView
from ms_graspcorrect.grasp_moment import HAND_CAMERA, robot_segmentation_ids

from .execution import plan_regrasp
from .grasp_prior import ObjectFrame
from .stability import ObjectModel


def follow_object(env, ik, config, b: int, look: dict):
    """(record, plan or ``None``, corrected pose or ``None``) for env ``b``: the record says whether
    the object was seen, how far it moved (``shift_mm``, ``turn_deg``) and whether the grasp
    followed it; the plan (T, 8) replaces the rest of the correction's when it did.

    ``look``: what the correction knew: the object's ``frame`` on o_t(g)-W and whether that view
    was ``whole``, the ``corrected`` pose, the policy's ``tcp``, the ``target_id`` and the ``grip``
    (opening and closing commands)."""
    c = config
    frame = capture(env, [HAND_CAMERA])[HAND_CAMERA][b]
    mask = frame.segmentation[0] == look["target_id"]
    rec = dict(seen=bool(mask.sum() >= c.min_pixels), followed=False)
    if not rec["seen"]:
        return rec, None, None
    model = ObjectModel.before_grasp(ObjectView.from_frame(frame, mask), frame.segmentation[0],
                                     robot_segmentation_ids(env), look["tcp"])
    before, now = look["frame"], ObjectFrame.from_model(model)
    shift, turn = object_motion(before, now)
    distance = float(np.linalg.norm(shift))
    rec.update(shift_mm=round(distance * 1000, 2), turn_deg=round(turn, 2))
    whole = (model.complete or now.circle) and (look["whole"] or before.circle)
    moved = distance > c.look_again_shift or abs(turn) > c.look_again_turn_deg
    if not (whole and moved and distance <= c.max_shift):
        return rec, None, None
    corrected = moved_with(look["corrected"], before.center, shift, turn)
    try:
        plan, _ = plan_regrasp(env, ik, b, look["tcp"], corrected, *look["grip"], c.back_off, c.descend_steps,
                               c.settle_steps, c.close_steps, retreat=False)
    except ValueError as e:  # unreachable where the object went: carry on as planned
        rec["error"] = str(e)
        return rec, None, None
    rec["followed"] = True
    return rec, plan, corrected


def object_top(view: ObjectView, min_pixels: int = 12) -> float | None:
    """Height (m) of the object's top in one view: the 98th percentile of its back-projected
    pixels' z, or ``None`` under ``min_pixels`` of them."""
    ys, xs = np.nonzero(view.mask & (view.depth > 0))
    if len(xs) < min_pixels:
        return None
    return float(np.percentile(view.backproject(np.stack([xs, ys], -1), view.depth[ys, xs])[:, 2], 98))


def object_rise(before: ObjectView, after: ObjectView) -> float | None:
    """How far the object's top rose from ``before`` (o_t(g)-W) to ``after`` (o_t(g)): a jaw that
    came down on a cup's rim tips the cup up before the jaws close, and opening the hand then lets
    it fall over (StackCups-v2: 7 of 7 successes the hook broke). ``None`` when either view has
    too little of it."""
    top0, top1 = object_top(before), object_top(after)
    return None if top0 is None or top1 is None else top1 - top0


def object_motion(before, after) -> tuple[np.ndarray, float]:
    """The object's move in the horizontal plane between two of its frames
    (:class:`~.grasp_prior.ObjectFrame`): (translation of its centre (2,), turn in deg about the
    vertical, the smallest its symmetry allows; 0 for a round object)."""
    shift = np.asarray(after.center, dtype=np.float64) - np.asarray(before.center, dtype=np.float64)
    if before.period_deg is None or after.period_deg is None:
        return shift, 0.0
    period = 360.0 if (before.polarity and after.polarity) else min(before.period_deg, after.period_deg)
    turn = np.degrees(np.arctan2(after.major[1], after.major[0]) - np.arctan2(before.major[1], before.major[0]))
    return shift, float(np.mod(turn + period / 2, period) - period / 2)


def moved_with(pose: np.ndarray, before_center: np.ndarray, shift: np.ndarray, turn_deg_: float) -> np.ndarray:
    """``pose`` (4, 4) carried along with an object that turned by ``turn_deg_`` about the vertical
    through ``before_center`` and then shifted by ``shift`` (xy)."""
    a = np.radians(turn_deg_)
    rz = np.eye(4)
    rz[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    move = np.eye(4)
    move[:2, 3] = np.asarray(before_center) + np.asarray(shift)
    back = np.eye(4)
    back[:2, 3] = -np.asarray(before_center)
    return move @ rz @ back @ pose
