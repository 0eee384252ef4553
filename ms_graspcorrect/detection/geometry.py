"""Object-aware sampling: the target's mask, its ordered contour, and 3D context from depth.

Candidates live on the contour, parameterised by arc length ``s`` (pixels) so that a round of the
iterative VQA can refit a 1D Gaussian around the chosen points. For each contour point the
inward normal gives the jaw's closing direction; marching along it across the mask finds the
antipodal exit point, and depth turns both into 3D points and an object width (Open3D estimates
the surface normals of the object's back-projected points for the antipodal score).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from ms_graspcorrect.cameras import CameraFrame


#: On a repaired view, how far (px) the segmenter's mask may lie from an occluder or the image's
#: border and still be cut off by it (a segmenter's boundary wanders by a pixel or two).
REPAIRED_GAP_PX = 2


class EmptyMaskError(ValueError):
    """The target is not visible: its mask covers (almost) nothing."""


@dataclass
class ObjectView:
    """The target in one frame: rgb (H, W, 3), depth (H, W) m, mask (H, W) bool, camera."""

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    intrinsic: np.ndarray  # (3, 3)
    extrinsic: np.ndarray  # (3, 4) world -> camera (OpenCV)
    #: From a frame a real camera's imperfections were repaired on (``CameraFrame.measured`` set:
    #: :mod:`ms_graspcorrect.perception_repair`): models fitted on it say so (``ObjectModel.robust``).
    repaired: bool = False
    #: On a repaired view: the segmenter's mask of the same object before the repair cleared its
    #: boundary (where the object met a finger or the image's border, it still does).
    raw_mask: np.ndarray | None = None

    @classmethod
    def from_frame(cls, frame: CameraFrame, mask: np.ndarray, b: int = 0) -> ObjectView:
        if mask.shape != frame.depth.shape[1:]:
            raise ValueError(f"mask shape {mask.shape} does not match the frame's {frame.depth.shape[1:]}")
        mask, raw = mask.astype(bool), None
        if frame.measured is not None and frame.raw_segmentation is not None:
            raw = np.isin(frame.raw_segmentation[b], np.unique(frame.segmentation[b][mask])) | mask
        return cls(frame.rgb[b], frame.depth[b], mask, frame.intrinsic[b], frame.extrinsic[b],
                   repaired=frame.measured is not None, raw_mask=raw)

    def near_outline(self, mask: np.ndarray) -> np.ndarray:
        """(H, W) bool: the pixels next to ``mask`` that tell whether something cuts it off: on an
        exact view its 8-neighbours; on a repaired one, also those within ``REPAIRED_GAP_PX`` of
        the segmenter's mask before the repair (InsertPeg-v2: a ring whose pixels beside the
        finger the repair had cleared read as whole, and its re-grasp was aimed up to 36 mm off)."""
        import cv2

        near = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        if self.repaired and self.raw_mask is not None:
            k = np.ones((2 * REPAIRED_GAP_PX + 1,) * 2, np.uint8)
            near |= cv2.dilate(self.raw_mask.astype(np.uint8), k).astype(bool)
        return near

    def backproject(self, uv: np.ndarray, depth: np.ndarray | None = None) -> np.ndarray:
        """World points (N, 3) of pixels ``uv`` (N, 2) (x, y: column and row indices) at their depth
        (or ``depth``). Pixel (u, v) covers [u, u + 1) x [v, v + 1) in the OpenCV intrinsic's image
        coordinates (SAPIEN's ``intrinsic_cv``), so its centre is at (u + 0.5, v + 0.5): without the
        half pixel every point was off by 1-3 mm (a block's top face 2.4-3.5 mm from its pose on the
        top camera, ``tests/test_cameras.py``)."""
        uv = np.atleast_2d(uv).astype(np.float64)
        if depth is None:
            depth = self.depth_at(uv)
        rays = np.c_[uv + 0.5, np.ones(len(uv))] @ self.k_inv.T
        cam = rays * np.asarray(depth)[:, None]
        r, t = self.extrinsic[:, :3], self.extrinsic[:, 3]
        return (cam - t) @ r  # R^T (x - t), row-wise

    def depth_at(self, uv: np.ndarray, radius: int = 2) -> np.ndarray:
        """Depth of the object's top surface near each pixel: a low percentile of the mask's depths
        in a small window (edge pixels mix in the background; inner side faces lie deeper)."""
        h, w = self.depth.shape
        xy = np.round(np.atleast_2d(uv)).astype(int)
        # Every window at once: the frame padded so that a window past the border holds no mask pixel.
        pad, size = 2 * radius + 1, 2 * radius + 1
        x = np.clip(xy[:, 0], -radius - 1, w + radius) + pad - radius
        y = np.clip(xy[:, 1], -radius - 1, h + radius) + pad - radius
        rows, cols = (y[:, None] + np.arange(size))[:, :, None], (x[:, None] + np.arange(size))[:, None, :]
        depth = np.pad(self.depth, pad)[rows, cols].reshape(len(xy), -1)
        inside = np.pad(self.mask, pad)[rows, cols].reshape(len(xy), -1)
        count = inside.sum(1)
        ordered = np.sort(np.where(inside, depth, np.inf), axis=1)  # each window's mask depths first
        out = np.empty(len(xy))
        for n in np.unique(count):  # windows of as many mask pixels: the same percentile per row
            rows_n = count == n
            out[rows_n] = np.percentile(ordered[rows_n, :n], 10, axis=1) if n else np.median(self.depth[self.mask])
        return out

    @functools.cached_property
    def k_inv(self) -> np.ndarray:
        """The inverse of the intrinsic (computed once per view)."""
        return np.linalg.inv(self.intrinsic)


@dataclass
class Contour:
    """The target's boundary (outer contour, then holes), ordered; ``arc`` is cumulative length in
    pixels over all its parts."""

    points: np.ndarray  # (N, 2) float (x, y)
    normals: np.ndarray  # (N, 2) inward unit normals
    arc: np.ndarray  # (N,)
    length: float

    def index(self, s: np.ndarray) -> np.ndarray:
        """Contour indices of arc positions ``s`` (wrapped around the closed contour)."""
        s = np.mod(np.asarray(s, dtype=np.float64), self.length)
        return np.clip(np.searchsorted(self.arc, s, side="right") - 1, 0, len(self.arc) - 1)


def ordered_contour(mask: np.ndarray, min_pixels: int = 12) -> Contour:
    """The boundary of ``mask``: its largest outer contour, then the contours of its holes (a
    ring's inner edge), each ordered, with inward normals; raises :class:`EmptyMaskError`."""
    m = mask.astype(np.uint8)
    if int(m.sum()) < min_pixels:
        raise EmptyMaskError(f"the target mask covers {int(m.sum())} pixels (< {min_pixels}): nothing to grasp")
    contours, hierarchy = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    outer = [i for i in range(len(contours)) if hierarchy[0][i][3] < 0]
    main = max(outer, key=lambda i: cv2.contourArea(contours[i]))
    holes = [i for i in range(len(contours)) if hierarchy[0][i][3] == main and len(contours[i]) >= 8]
    parts = [contours[i][:, 0, :].astype(np.float64) for i in [main, *holes]]
    if len(parts[0]) < 8:
        raise EmptyMaskError(f"the target's contour has {len(parts[0])} points: too small to sample")
    points, normals, arcs, offset = [], [], [], 0.0
    for c in parts:
        points.append(c)
        normals.append(_inward_normals(c, mask))
        seg = np.linalg.norm(np.diff(np.r_[c, c[:1]], axis=0), axis=1)
        arcs.append(offset + np.r_[0.0, np.cumsum(seg)[:-1]])
        offset += float(seg.sum())
    return Contour(points=np.concatenate(points), normals=np.concatenate(normals), arc=np.concatenate(arcs),
                   length=offset)


def _inward_normals(c: np.ndarray, mask: np.ndarray, k: int = 3) -> np.ndarray:
    """Unit normals of a closed pixel contour pointing into ``mask`` (smoothed over 2k+1 points)."""
    padded = np.r_[c[-k:], c, c[:k]]
    kernel = np.ones(2 * k + 1) / (2 * k + 1)
    smooth = np.stack([np.convolve(padded[:, i], kernel, mode="valid") for i in range(2)], -1)
    tangent = np.roll(smooth, -1, 0) - np.roll(smooth, 1, 0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True) + 1e-9
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], -1)
    h, w = mask.shape
    probe = np.round(c + 2.5 * normal).astype(int)
    inside = mask[probe[:, 1].clip(0, h - 1), probe[:, 0].clip(0, w - 1)]
    return normal if inside.mean() >= 0.5 else -normal


def march_across(mask: np.ndarray, start: np.ndarray, direction: np.ndarray, max_steps: int = 400) -> np.ndarray:
    """Last mask pixel on the ray from ``start`` along ``direction`` (the antipodal exit point)."""
    h, w = mask.shape
    p = np.asarray(start, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64) / (np.linalg.norm(direction) + 1e-9)
    # Every half-pixel step at once; the walk ends at the image's border or where it leaves the
    # mask after having entered it, and the last mask point before that is the exit.
    q = p + (np.arange(1, max_steps) * 0.5)[:, None] * d
    xy = np.rint(q).astype(int)
    out = ~((xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h))
    end = int(np.argmax(out)) if out.any() else len(q)
    hit = mask[xy[:end, 1], xy[:end, 0]]
    if not hit.any():
        return p.copy()
    first = int(np.argmax(hit))
    left = ~hit[first:]
    stop = first + int(np.argmax(left)) if left.any() else end
    return q[stop - 1]


@dataclass
class ObjectCloud:
    """The target's back-projected pixels as an Open3D cloud (outliers removed, normals estimated)."""

    cloud: o3d.geometry.PointCloud
    center: np.ndarray  # (3,) world
    extent: float  # largest horizontal side of its axis-aligned box (m)


def object_cloud(view: ObjectView, voxel: float = 0.002) -> ObjectCloud:
    """Open3D cloud of the target: every mask pixel at its depth, voxel-downsampled, with
    statistical outliers (mixed edge pixels) removed and normals estimated."""
    ys, xs = np.nonzero(view.mask)
    pts = view.backproject(np.stack([xs, ys], -1).astype(np.float64), view.depth[ys, xs])
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(voxel)
    if len(cloud.points) >= 20:
        cloud, _ = cloud.remove_statistical_outlier(nb_neighbors=16, std_ratio=2.0)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4 * voxel, max_nn=30))
    box = cloud.get_axis_aligned_bounding_box()
    return ObjectCloud(cloud, np.asarray(box.get_center()), float(max(box.get_extent()[:2].max(), 1e-3)))
