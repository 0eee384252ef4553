"""A box on a table seen straight down by a pinhole camera: a real depth image and mask, for
testing the stability model and the grasp choice on shapes whose answers are known."""

from __future__ import annotations

import numpy as np

from ms_graspcorrect.detection.geometry import ObjectView


def box_view(length: float, width: float, height: float, yaw_deg: float = 0.0, center=(0.0, 0.0),
             dark_end: bool = False, size: int = 200, focal: float = 220.0, camera_height: float = 0.35,
             disc: bool = False, cross: bool = False, camera_xy=None, handle: float = 0.0,
             hole: float = 0.0, corners: int = 0) -> ObjectView:
    """The box's top face (+x half dark when ``dark_end``: a peg's coloured head) from above; with
    ``disc``, a cylinder's (diameter ``length``), with a mug's handle ``handle`` long (8 mm wide)
    toward +x when ``handle > 0``; with ``cross``, a plus of two such bars; with ``hole > 0``, a
    square ring (a centred square hole of that side through the box); with ``corners`` >= 3, a
    regular polygon of that many corners on a circle of diameter ``length`` (a triangular prism's
    top), one corner along the yaw. The camera looks down from
    above ``camera_xy`` (default: the box's centre)."""
    k = np.array([[focal, 0, size / 2], [0, focal, size / 2], [0, 0, 1.0]])
    rot = np.diag([1.0, -1.0, -1.0])  # world -> camera: looking down, image y toward world -y
    cam_xy = center if camera_xy is None else camera_xy
    cam = np.array([cam_xy[0], cam_xy[1], camera_height])
    ext = np.c_[rot, -rot @ cam]
    v, u = np.mgrid[0:size, 0:size]
    rays = np.stack([(u + 0.5 - size / 2) / focal, (v + 0.5 - size / 2) / focal, np.ones_like(u, dtype=float)], -1)  # pixel centres
    # The top face at z = height: camera depth camera_height - height.
    d_top = camera_height - height
    world = (rays * d_top) @ rot + cam  # R^T x + c (rot is its own inverse)
    a = np.radians(yaw_deg)
    major, minor = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    rel = world[..., :2] - np.asarray(center)
    s, t = rel @ major, rel @ minor
    mask = (np.hypot(s, t) <= length / 2) if disc else (np.abs(s) <= length / 2) & (np.abs(t) <= width / 2)
    if disc and handle > 0:
        mask |= (s >= 0) & (s <= length / 2 + handle) & (np.abs(t) <= 0.004)
    if cross:
        mask |= (np.abs(t) <= length / 2) & (np.abs(s) <= width / 2)
    if corners >= 3:  # inside every side: the apothem along each side's normal
        normals = np.radians(yaw_deg + 180.0 / corners + 360.0 / corners * np.arange(corners))
        apothem = length / 2 * np.cos(np.pi / corners)
        mask = np.all([rel @ np.array([np.cos(n), np.sin(n)]) <= apothem for n in normals], axis=0)
    if hole > 0:
        mask &= ~((np.abs(s) < hole / 2) & (np.abs(t) < hole / 2))
    depth = np.where(mask, d_top, camera_height)
    rgb = np.full((size, size, 3), 120, np.uint8)
    rgb[mask] = (230, 230, 230)
    if dark_end:
        rgb[mask & (s > 0)] = (200, 40, 40)
    return ObjectView(rgb, depth.astype(np.float32), mask, k.astype(np.float32), ext.astype(np.float32))


def top_down_tcp(x: float, y: float, z: float, closing_yaw_deg: float) -> np.ndarray:
    """A TCP pose with the approach straight down and the closing axis at ``closing_yaw_deg``."""
    a = np.radians(closing_yaw_deg)
    y_ax = np.array([np.cos(a), np.sin(a), 0.0])
    z_ax = np.array([0.0, 0.0, -1.0])
    pose = np.eye(4)
    pose[:3, :3] = np.stack([np.cross(y_ax, z_ax), y_ax, z_ax], -1)
    pose[:3, 3] = (x, y, z)
    return pose
