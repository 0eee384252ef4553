"""An object the policy's jaw tipped up before its jaws closed: letting go would drop it.

A jaw that comes down on a cup's rim tips the cup onto its base's edge before the jaws close; the
policy's own grasp still carries it, but a re-grasp opens the hand first and the cup falls. Two
measures on the hand camera's views at o_t(g)-W (``before``) and o_t(g) (``after``):

- :func:`object_rise`: how far the object's top rose. It reads a cup tipped onto its edge up to
  about 25 deg, but then saturates: a 72 mm rim tilted 24 and 44 deg about a 50 mm base puts its
  highest point at nearly the same height (StackCups-v2's exact-hook losses rose 0-12 mm, the
  re-grasps that worked 6-11 mm).
- :func:`top_tilt`: the tilt of the plane the object's top rests in, its supporting plane from
  above (a cup's rim, a block's top face). On the exact hook's StackCups-v2 re-grasps the cup's
  tilt at t(g) decided: tilted <= 24 deg, 7 of 7 episodes succeeded; >= 35 deg, 0 of 7; and the
  plane read 3-16 deg on cups 0-16 deg, 24 on 24, 37-59 on 35-52.
"""

from __future__ import annotations

import numpy as np

from ms_graspcorrect.detection.geometry import ObjectView


def _points(view: ObjectView, min_pixels: int) -> np.ndarray | None:
    """(N, 3) world points of the object's pixels with depth, or ``None`` under ``min_pixels``."""
    ys, xs = np.nonzero(view.mask & (view.depth > 0))
    return None if len(xs) < min_pixels else view.backproject(np.stack([xs, ys], -1), view.depth[ys, xs])


def object_top(view: ObjectView, min_pixels: int = 12) -> float | None:
    """Height (m) of the object's top in one view: the 98th percentile of its back-projected
    pixels' z, or ``None`` under ``min_pixels`` of them."""
    p = _points(view, min_pixels)
    return None if p is None else float(np.percentile(p[:, 2], 98))


def object_rise(before: ObjectView, after: ObjectView) -> float | None:
    """How far the object's top rose from ``before`` (o_t(g)-W) to ``after`` (o_t(g)): a jaw that
    came down on a cup's rim tips the cup up before the jaws close, and opening the hand then lets
    it fall over (StackCups-v2: 7 of 7 successes the hook broke). ``None`` when either view has
    too little of it."""
    top0, top1 = object_top(before), object_top(after)
    return None if top0 is None or top1 is None else top1 - top0


def plane_normals(step_deg: float = 2.0, steepest_deg: float = 60.0) -> np.ndarray:
    """(K, 3) unit normals, the vertical and rings of them every ``step_deg`` of tilt up to
    ``steepest_deg``, about ``step_deg`` apart along each ring."""
    out = [np.array([0.0, 0.0, 1.0])]
    for tilt in np.radians(np.arange(step_deg, steepest_deg + 1e-9, step_deg)):
        k = max(6, int(round(2 * np.pi * np.sin(tilt) / np.radians(step_deg))))
        a = np.arange(k) * 2 * np.pi / k
        out.extend(np.stack([np.sin(tilt) * np.cos(a), np.sin(tilt) * np.sin(a), np.full(k, np.cos(tilt))], -1))
    return np.array(out)


_NORMALS = plane_normals()


def top_tilt(view: ObjectView, tolerance: float = 0.002, above_share: float = 0.01, max_points: int = 2000,
             min_pixels: int = 60) -> float | None:
    """Tilt (deg from horizontal) of the plane the object's top rests in, or ``None`` under
    ``min_pixels`` back-projected pixels.

    For each of :func:`plane_normals` (up to 60 deg from the vertical: a flat of a cup's wall, 82
    deg, would otherwise count), the object's supporting plane from above along it: the plane
    with ``above_share`` of its points over it (a stray pixel does not hold it up). The one with
    the most points within ``tolerance`` (m) of it is the top (a cup's rim, a block's face),
    refitted to those points by least squares. Deterministic: over ``max_points`` points, a
    fixed subset."""
    p = _points(view, min_pixels)
    if p is None:
        return None
    if len(p) > max_points:
        p = p[np.random.default_rng(0).choice(len(p), max_points, replace=False)]
    h = p @ _NORMALS.T  # (points, normals): each point's height along each normal
    k = int((1 - above_share) * (len(p) - 1))
    near = np.abs(h - np.partition(h, k, axis=0)[k]) <= tolerance
    q = p[near[:, int(np.argmax(near.sum(axis=0)))]]
    normal = np.linalg.svd(q - q.mean(axis=0), full_matrices=False)[2][-1]
    return float(np.degrees(np.arccos(min(1.0, abs(normal[2])))))


def tipped(before: ObjectView, after: ObjectView, config) -> str | None:
    """Why the policy's grasp must be kept because its jaw tipped the object up (a reason for the
    record), or ``None``; ``config``: the hook's :class:`~.config.ExecutionConfig`. Tipped: its top
    rose more than ``max_rise`` (m) from ``before`` to ``after``; or it rose more than
    ``min_tip_rise`` and the plane its top rests in tilted more than ``max_tip_deg`` further (a
    cup tipped 30 deg onto its base's edge lifts its rim 20 mm; the rise tells a tip from a view
    whose rim is too short to fix the plane: StackCups-v2 seed 1002, an upright cup whose arc of
    rim at o_t(g) read 45 deg and rose 1 mm). ``None`` for a measure turns it off; nothing is
    tipped when either view has too little of the object."""
    rise = object_rise(before, after)
    if rise is None:
        return None
    max_rise, max_tip_deg = config.max_rise, config.max_tip_deg
    if max_rise is not None and rise > max_rise:
        return f"object-tipped: its top rose {1000 * rise:.0f} mm by t(g); letting go would drop it"
    if max_tip_deg is None or rise <= config.min_tip_rise:
        return None
    tilt = top_tilt(after)
    if tilt is None or tilt <= max_tip_deg:  # no tilt before can make it more: o_t(g)-W's not read
        return None
    tilt0 = top_tilt(before)
    if tilt - (tilt0 or 0.0) <= max_tip_deg:
        return None
    return (f"object-tipped: its top tilted from {tilt0 or 0.0:.0f} to {tilt:.0f} deg and rose {1000 * rise:.0f} mm "
            "by t(g); letting go would drop it")
