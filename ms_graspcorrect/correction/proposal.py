"""The route's grasp for one correction: detection on o_t(g)-W, the goal image, the action route's
pose (stages 2-3 of :mod:`.hook`), each stage timed into the record."""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
import torch

from ms_graspcorrect.grasp_moment import robot_segmentation_ids
from ms_graspcorrect.kinematics import matrix_to_quat

from .config import CorrectionConfig
from .records import CorrectionRecord
from .routes import CorrectionContext, is_reference


def route_proposal(env, detector, route, composer, config: CorrectionConfig, rec: CorrectionRecord, st: dict,
                   stage: Callable[[CorrectionRecord, str, float], None]) -> np.ndarray | None:
    """The route's grasp (4x4, world), or ``None`` with the reason recorded. ``st``: the hook's
    frames and poses (``frame``, ``pre``, ``view``, ``tcp``, ``tcp_pre``, ``base_m``, ``target_id``);
    ``stage(rec, name, t0)``: records a stage's time and enforces the budget."""
    contacts, goal = None, None
    if not is_reference(route):
        t0 = time.perf_counter()
        det = detector.detect(st["view"], rec.description, st["tcp_pre"][:3, 1], st["base_m"][:3, 3],
                              keep_images=config.log_dir is not None)
        rec.note_detection(det)  # ok, VLM calls, backend, fallback and why
        for k, img in det.images.items():
            rec.images[f"detection_{k}"] = img
        stage(rec, "detection", t0)
        if det.unavailable:  # a VLM failed and the offline fallback is off: keep the policy's grasp, in every mode
            from ms_graspcorrect.detection.detector import DetectionUnavailable

            raise DetectionUnavailable(f"detection failed: {det.reason}")
        if not det.ok:
            rec.reason = f"detection failed: {det.reason}"
            return None
        if det.fallback and not rec.reason:
            rec.reason = f"detected by the offline fallback ({det.fallback_reason})"
        contacts = np.array([det.left_world, det.right_world], dtype=np.float64)
        if rec.contacts is None:
            rec.contacts = contacts.round(5).tolist()
        if route.needs_goal_image or config.compose_goal:
            t0 = time.perf_counter()
            goal = compose_goal(env, composer, rec, st, contacts)
            stage(rec, "goal", t0)
        if route.needs_goal_image and not goal.ok:
            rec.reason = f"no goal image: {goal.reason}"
            return None
    t0 = time.perf_counter()
    local = np.linalg.inv(st["base_m"]) @ st["tcp"]
    ctx = CorrectionContext(env=env, b=st["b"], frame=st["frame"], pre_frame=st["pre"], tcp_world=st["tcp"],
                            action=np.r_[local[:3, 3], matrix_to_quat(torch.as_tensor(local[None, :3, :3]))[0].numpy(), 1.0],
                            contacts=contacts, goal=goal)
    pose = np.asarray(route.corrected_pose(ctx), dtype=np.float64)
    stage(rec, "route", t0)
    return pose


def route_candidates(route, detector, config: CorrectionConfig, rec: CorrectionRecord,
                     propose: Callable[[], np.ndarray | None]) -> tuple[Callable[[bool], list], bool]:
    """(proposals, prefer) for :func:`~.grasp_choice.choose_grasp`: ``proposals(nothing_found)``
    lists the route's grasp (``propose()``: :func:`route_proposal` for this correction) as
    ``(name, pose, intent)`` where detection is due (``config.detect``: ``always``, ``auto`` where
    the route is preferred, or only when no stable grasp was found), and ``prefer`` whether the
    route's grasp is preferred to the nearest stable one (a goal-image route, a VLM, or the
    ``gated`` strategy). Intent: contacts a VLM chose (not its offline fallback's), or a GCBC action."""
    vlm = detector.selector.name != "offline-geometry"
    prefer = route.needs_goal_image or vlm or config.strategy == "gated"
    detect = config.detect == "always" or (config.detect == "auto" and prefer)

    def proposals(nothing_found: bool) -> list:
        if not (detect or (nothing_found and config.detect != "never")):
            return []
        pose = propose()
        intent = route.needs_goal_image or (vlm and not rec.detection_fallback)
        return [] if pose is None else [(route.name, pose, intent)]

    return proposals, prefer


def compose_goal(env, composer, rec: CorrectionRecord, st: dict, contacts: np.ndarray):
    """Stage 2: the goal image o*_t(g) for ``contacts`` from both frames, noted in the record."""
    frame, seg = st["frame"], st["frame"].segmentation[0]
    goal = composer.compose(frame, contacts, st["tcp"], seg == st["target_id"],
                            np.isin(seg, robot_segmentation_ids(env)),
                            pre_frame=st["pre"], pre_object_mask=st["pre"].segmentation[0] == st["target_id"])
    rec.goal_ok, rec.goal_reason = goal.ok, goal.reason
    if goal.ok:
        rec.images.update(goal=goal.rgb, background=goal.background)
    return goal
