"""The grasp moment t(g), from the policy's action, the jaws' joints and the hand camera alone.

An env triggers at the step whose action commands the jaws to close (gripper command below
``close_below``; ManiSkill's Panda: -1 closed, +1 open) while both finger joints are open (above
``open_above``) and a movable object lies between the jaws: at least ``min_pixels`` pixels of the
hand camera's frame belong to a movable (dynamic) actor and, back-projected with their depth, fall
inside the jaws' box in the TCP frame (across the pads' width plus a margin, wider on a frame
repaired for imperfect sensing, within the jaws' present span along the closing axis, from a
little above the pads to the fingertips).

Nothing here reads an object's pose from the simulator: which segmentation ids are movable comes
from the scene's structure (its dynamic actors), the rest from the camera, the TCP link and the
finger joints. The camera is rendered only at steps whose action closes open jaws.

A task of several grasps (PlaceCups-v2's mugs) triggers once per grasp: the jaws must open again
before the next closing counts, and :func:`grasp_limit` says how many grasps an episode has.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ms_graspcorrect.cameras import CameraFrame
from ms_graspcorrect.detection.geometry import ObjectView


def movable_ids(u, b: int = 0) -> np.ndarray:
    """Segmentation ids of env ``b``'s movable (dynamic) actors: the scene's structure, no poses."""
    ids = [int(a.per_scene_id[b]) for a in u.scene.actors.values() if getattr(a, "px_body_type", "") == "dynamic"]
    return np.asarray(sorted(ids), dtype=np.int32)


@dataclass(frozen=True)
class TriggerConfig:
    close_below: float = 0.0
    open_above: float = 0.015
    min_pixels: int = 12
    margin: float = 0.006  # m, added to the pads' half-width across them
    #: m, the margin on a repaired frame (imperfect sensing): a segmenter's boundary error and a
    #: depth camera's dropout at the object's edge take its outermost pixels, the ones nearest a
    #: finger. On SortShape-v2 seed 2006 a shape beside the pads held 10-13 px of the exact box
    #: and 0-4 of the noisy one; with 9 mm, 48-54 (the exact hook corrected it; the noisy one
    #: never triggered).
    repaired_margin: float = 0.009
    pad_half_width: float = 0.009
    above: float = 0.03  # m above the TCP (toward the hand) that still counts as between the jaws
    below: float = 0.012  # m below the TCP: the fingertips


class GraspTrigger:
    """Per env: the action closes open jaws around a movable object (see the module docstring)."""

    def __init__(self, config: TriggerConfig | None = None):
        self.config = config or TriggerConfig()

    def closing_open_jaws(self, env, action: torch.Tensor) -> np.ndarray:
        """(B,) the action closes the jaws while both are open (no rendering)."""
        c = self.config
        closing = (action[:, -1] < c.close_below).cpu().numpy()
        if not closing.any():  # the common case, decided without touching the simulator
            return closing
        fingers = env.unwrapped.agent.robot.get_qpos()[:, -2:].cpu().numpy()
        return closing & (fingers > c.open_above).all(-1)

    def between_jaws(self, env, frame: CameraFrame, b: int) -> dict[int, int]:
        """Movable segmentation id -> pixels of env ``b``'s ``frame`` inside the jaws' box."""
        c, u = self.config, env.unwrapped
        seg, depth = frame.segmentation[b], frame.depth[b]
        sel = np.isin(seg, movable_ids(u, b)) & (depth > 0)
        if not sel.any():
            return {}
        ys, xs = np.nonzero(sel)
        world = ObjectView.from_frame(frame, sel, b).backproject(np.stack([xs, ys], -1), depth[ys, xs])
        tcp = u.agent.tcp.pose.to_transformation_matrix()[b].cpu().numpy().astype(np.float64)
        q = (world - tcp[:3, 3]) @ tcp[:3, :3]
        half_span = float(u.agent.robot.get_qpos()[b, -2:].mean())
        margin = c.margin if frame.measured is None else c.repaired_margin
        inside = ((np.abs(q[:, 0]) <= c.pad_half_width + margin) & (np.abs(q[:, 1]) <= half_span)
                  & (q[:, 2] >= -c.above) & (q[:, 2] <= c.below))
        ids, counts = np.unique(seg[ys[inside], xs[inside]], return_counts=True)
        return {int(i): int(n) for i, n in zip(ids, counts) if n >= c.min_pixels}


def grasp_limit(u, max_corrections: int | None) -> np.ndarray:
    """(B,) how many grasps of the episode just reset the hook handles (``max_corrections``, or
    with ``None`` the task's ``grasps_needed``; 1 where a task does not say)."""
    if max_corrections is not None:
        return np.full(u.num_envs, int(max_corrections))
    needed = getattr(u, "grasps_needed", None)
    return np.ones(u.num_envs, int) if needed is None else np.maximum(needed.cpu().numpy().astype(int), 1)
