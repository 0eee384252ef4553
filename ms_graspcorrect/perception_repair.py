"""Frames as a real camera gives them, made fit to judge a grasp on, and how far to trust them.

A depth camera leaves holes (edges, dark and shiny surfaces, out of range) and flying pixels; a
segmenter from RGB bleeds masks into the background or a touching object. The hook, when told its
frames are imperfect (:class:`PerceptionConfig`, on by default under realistic sensing:
:mod:`ms_graspcorrect.sensing`), repairs each frame it sees before any stage uses it
(:func:`repair_frame`):

1. **masks refined against depth edges**: a small hole in an object's mask (at most ``hole_px``
   pixels, enclosed by it) whose depth lies on the object's surface is closed, as SAM's
   ``remove_small_regions`` does with a mask's holes; then, in the band ``band_px`` wide inside
   each mask's boundary, a pixel leaves the mask when it has no depth or its depth is more than
   ``margin_m`` off the object's surface there (:func:`off_surface`: the plane through the mask's
   inner pixels in a ``window_px`` window, and the depth range of those of them that are not
   jumps, the rule of step 2 applied to the inner pixels alone): a segmenter's bleed onto the
   background, a stereo camera's flying pixel or edge dropout. A mask is never grown by depth (a flying pixel at the edge has the object's depth as
   often as not; a boundary filled from the object's depth measured 5-8 mm too wide on
   InsertPeg-v2's ring), and never against another object, where depth cannot tell;
2. **outliers out of the masks**: a pixel whose depth is more than ``jump_m`` from the median of
   its object's measured neighbours (3x3) is a flying pixel or a mask that bled across a depth
   edge; it leaves its object's mask (label 0, its depth kept);
3. **holes filled**: a pixel of an object without depth takes the median of its object's
   measured neighbours, growing inwards from the hole's rim (up to ``fill_iterations`` px), so
   the back-projected points stay on the object's surface.

What was measured is kept (``CameraFrame.measured``) so that :func:`target_confidence` can say how
much of the target the hook has to judge on: the fraction of its mask with depth once repaired
(measured, or filled), times the fraction that was not an outlier. Below ``min_confidence`` the
hook looks at up to ``retries`` earlier frames (a segmenter that misses the target on one frame
often finds it on the next), and when none reaches it keeps the policy's grasp (it does not
correct on data it cannot judge) and says so in the record.

The steps are for imperfect frames; they are not run on the simulator's exact ones.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ms_graspcorrect.cameras import CameraFrame


@dataclass(frozen=True)
class PerceptionConfig:
    """How the hook treats imperfect frames.

    Attributes:
        repair: ``auto`` (default): repair and gate when the sensing is realistic, never on the
            simulator's exact frames (so exact runs are unchanged); ``always`` (a real camera);
            ``never``.
        band_px, window_px, margin_m: the refinement's band inside each mask's boundary, the
            window the object's depth is taken in, and how far from it a band pixel's depth may be.
        band_test: ``surface`` (default: :func:`off_surface`) or ``mean`` (the first version:
            the inner pixels' mean depth in the window, which clears a cup's outline; kept to
            measure against, ``benchmarks/sensing_choices.py``).
        hole_px: the largest mask hole on the object's surface that is closed.
        jump_m: a depth this far from its object's neighbours' median is an outlier.
        fill_iterations: how many pixels deep a hole is filled from its rim; deeper ones stay
            without depth (and out of the mask).
        min_confidence: below this target confidence on o_t(g)-W the hook looks at earlier
            frames, and keeps the policy's grasp when none reaches it.
        retries: how many earlier frames it looks at; also how many more looks a grasp moment
            whose frame shows nothing between the jaws gets (:meth:`~ms_graspcorrect.correction.seeing.HookEyes.between_jaws`).
        second_view: what a second view before a correction does where it keeps the policy's
            grasp (:meth:`~ms_graspcorrect.correction.seeing.HookEyes.second_view_keeps`):
            ``record`` (default: its verdict goes in the record, the correction goes ahead) or
            ``keep`` (the policy's grasp is kept: the first rounds' behaviour). On 620 realistic
            episodes keeping cost 7 successes and saved 1 (docs/sensing.md, item 5).
    """

    repair: str = "auto"
    band_px: int = 2
    window_px: int = 9
    margin_m: float = 0.003
    band_test: str = "surface"
    hole_px: int = 16
    jump_m: float = 0.01
    fill_iterations: int = 6
    min_confidence: float = 0.6
    retries: int = 2
    second_view: str = "record"

    def __post_init__(self):
        if self.repair not in ("auto", "always", "never"):
            raise ValueError(f"repair must be 'auto', 'always' or 'never'; got {self.repair!r}")
        if self.second_view not in ("record", "keep"):
            raise ValueError(f"second_view must be 'record' or 'keep'; got {self.second_view!r}")
        if self.band_test not in ("surface", "mean"):
            raise ValueError(f"band_test must be 'surface' or 'mean'; got {self.band_test!r}")
        if self.band_px < 0 or self.window_px < 3 or self.window_px % 2 == 0:
            raise ValueError(f"band_px must be >= 0 and window_px odd and >= 3; got {self.band_px}, {self.window_px}")
        if self.hole_px < 0:
            raise ValueError(f"hole_px must be >= 0; got {self.hole_px}")
        if not self.margin_m >= 0:
            raise ValueError(f"margin_m must be >= 0; got {self.margin_m}")
        if not self.jump_m > 0:
            raise ValueError(f"jump_m must be > 0; got {self.jump_m}")
        if self.fill_iterations < 0:
            raise ValueError(f"fill_iterations must be >= 0; got {self.fill_iterations}")
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0; got {self.retries}")
        if not 0 <= self.min_confidence <= 1:
            raise ValueError(f"min_confidence must be between 0 and 1; got {self.min_confidence}")

    def active(self, sensing_mode: str) -> bool:
        return self.repair == "always" or (self.repair == "auto" and sensing_mode != "exact")


def _neighbours(a: np.ndarray, fill) -> np.ndarray:
    """(9, H, W): ``a`` shifted by every offset of a 3x3 window (``fill`` past the border)."""
    h, w = a.shape
    p = np.pad(a, 1, constant_values=fill)
    return np.stack([p[dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)])


def _object_median(depth: np.ndarray, seg: np.ndarray, usable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: the median depth of the usable 3x3 neighbours with the pixel's own label, and
    how many there are."""
    d = _neighbours(np.where(usable, depth, np.nan), np.nan)
    same = _neighbours(seg, -1) == seg[None]
    d = np.where(same, d, np.nan)
    count = np.isfinite(d).sum(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows: no neighbour, count says so
        med = np.nanmedian(d, axis=0)
    return med, count


def _jumps(depth: np.ndarray, seg: np.ndarray, usable: np.ndarray, jump_m: float) -> np.ndarray:
    """Step 2's outlier rule: where a pixel's depth is more than ``jump_m`` from the median of its
    usable 3x3 neighbours with its own label (with at least 3 of them)."""
    med, count = _object_median(depth, seg, usable)
    return (count >= 3) & (np.abs(depth - np.nan_to_num(med)) > jump_m)


def _local_mean(depth: np.ndarray, sel: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: the mean depth of the ``sel`` pixels in its k x k window, and their count."""
    count = cv2.boxFilter(sel.astype(np.float32), -1, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)
    total = cv2.boxFilter(np.where(sel, depth, 0).astype(np.float32), -1, (k, k), normalize=False,
                          borderType=cv2.BORDER_CONSTANT)
    return total / np.maximum(count, 1), count


def _local_envelope(depth: np.ndarray, sel: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: the least and the greatest depth of the ``sel`` pixels in its k x k window
    (+-1000 m where there are none)."""
    big, kernel = np.float32(1e3), np.ones((k, k), np.uint8)
    lo = cv2.erode(np.where(sel, depth, big).astype(np.float32), kernel, borderType=cv2.BORDER_CONSTANT,
                   borderValue=float(big))
    hi = cv2.dilate(np.where(sel, depth, -big).astype(np.float32), kernel, borderType=cv2.BORDER_CONSTANT,
                    borderValue=float(-big))
    return lo, hi


def _local_plane(depth: np.ndarray, sel: np.ndarray, k: int, where: np.ndarray) -> np.ndarray:
    """At the ``where`` pixels (else 0): the depth there of the least-squares plane (in pixel
    coordinates) through the ``sel`` pixels of its k x k window; their mean where fewer than 6 or
    collinear (no plane)."""
    h, w = depth.shape
    yy, xx = (a.astype(np.float64) for a in np.indices((h, w)))
    s, d = sel.astype(np.float64), np.where(sel, depth, 0.0).astype(np.float64)
    box = lambda a: cv2.boxFilter(a, -1, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)[where]  # noqa: E731
    n, sx, sy, sxy = box(s), box(s * xx), box(s * yy), box(s * xx * yy)
    a = np.stack([np.stack([n, sx, sy], -1), np.stack([sx, box(s * xx * xx), sxy], -1),
                  np.stack([sy, sxy, box(s * yy * yy)], -1)], -2)
    rhs = np.stack([box(d), box(d * xx), box(d * yy)], -1)
    out = rhs[:, 0] / np.maximum(n, 1)  # the mean
    a = a + 1e-6 * np.eye(3)
    fit = (n >= 6) & (np.abs(np.linalg.det(a)) > 1e-9)
    if fit.any():
        coef = np.linalg.solve(a[fit], rhs[fit][..., None])[..., 0]
        px, py = xx[where][fit], yy[where][fit]
        out[fit] = coef[:, 0] + coef[:, 1] * px + coef[:, 2] * py
    full = np.zeros((h, w), np.float32)
    full[where] = out
    return full


def off_surface(depth: np.ndarray, core: np.ndarray, config: PerceptionConfig,
                where: np.ndarray | None = None, envelope: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool, at the ``where`` pixels (default: all): depths off the object's surface near them, the surface given by its ``core``
    pixels (measured, well inside its mask): more than ``margin_m`` from the plane through the core
    in the ``window_px`` window *and* outside the core's depth range there widened by ``margin_m``
    (the range from the ``envelope`` pixels where given: the hook passes the core's pixels that
    are not jumps, step 2's rule applied to the core alone, :func:`_jumps`).
    The plane keeps a steep wall seen obliquely (a cup's side: its depth changes by millimetres a
    pixel); the range keeps a thin rim beside a deep inside (a mug's, where the plane through rim and
    inside misses both). The first version, the core's mean depth (``band_test="mean"``), cleared
    a mug's whole outline: on PlaceCups-v1 and -v2 the choice on noisy frames found the exact
    frame's correction at the same place 40 times in 135, against 91 with this test
    (``benchmarks/sensing_choices.py``, docs/sensing.md)."""
    c = config
    where = np.ones(depth.shape, bool) if where is None else where
    plane = _local_plane(depth, core, c.window_px, where)
    lo, hi = _local_envelope(depth, core if envelope is None else envelope, c.window_px)
    return where & (np.abs(depth - plane) > c.margin_m) & ((depth < lo - c.margin_m) | (depth > hi + c.margin_m))


def close_small_holes(depth: np.ndarray, mask: np.ndarray, free: np.ndarray, d_obj: np.ndarray, n_obj: np.ndarray,
                      config: PerceptionConfig) -> np.ndarray:
    """(H, W) bool: ``mask`` with its holes of at most ``hole_px`` pixels closed where they are free
    (``free``) and lie on the object's surface (every measured pixel within ``margin_m`` of the
    object's local depth ``d_obj``; a hole without depth at all is a segmenter's too). A hole showing
    what lies behind the object (a ring's) keeps it open."""
    if config.hole_px == 0:
        return mask
    n, labels, stats, _ = cv2.connectedComponentsWithStats((~mask).astype(np.uint8), connectivity=4)
    out = mask.copy()
    h, w = mask.shape
    for k in range(1, n):
        x, y, bw, bh, area = stats[k]
        if area > config.hole_px or x == 0 or y == 0 or x + bw == w or y + bh == h:
            continue  # too large, or open to the image's border (not enclosed)
        hole = labels == k
        if not free[hole].all():
            continue
        d = depth[hole]
        near = n_obj[hole] > 0
        seen = (d > 0) & near
        if (d > 0).any() and not (seen.any() and (np.abs(d[seen] - d_obj[hole][seen]) <= config.margin_m).all()):
            continue
        out |= hole
    return out


def refine_masks(depth: np.ndarray, seg: np.ndarray, objects: np.ndarray, free: np.ndarray,
                 config: PerceptionConfig) -> np.ndarray:
    """(H, W) ``seg`` with each object's small surface holes closed and its boundary band cleared
    of what is not the object's surface (step 1 of :func:`repair_frame`). ``objects``: the pixels
    of labels to refine; ``free``: the pixels a closed hole may take (background and ground: not
    the robot, not another object)."""
    c, out = config, seg.copy()
    measured = depth > 0
    kernel = np.ones((2 * c.band_px + 1,) * 2, np.uint8)
    for label in np.unique(seg[objects]):
        mask = seg == label
        core = cv2.erode(mask.astype(np.uint8), kernel).astype(bool)
        d_obj, n_obj = _local_mean(depth, core & measured, c.window_px)
        closed = close_small_holes(depth, mask, free, d_obj, n_obj, c)
        out[closed] = label
        if c.band_px == 0:
            continue
        if (closed != mask).any():  # holes closed: the object's depth from its new core
            mask = closed
            core = cv2.erode(mask.astype(np.uint8), kernel).astype(bool)
            d_obj, n_obj = _local_mean(depth, core & measured, c.window_px)
        band = mask & ~core & (n_obj > 0)
        if c.band_test == "surface":
            inner = core & measured
            steady = inner & ~_jumps(depth, mask.astype(np.int32), inner, c.jump_m)  # the range from these
            off = off_surface(depth, inner, c, where=band & measured, envelope=steady)
        else:
            off = np.abs(depth - d_obj) > c.margin_m
        out[band & (~measured | off)] = 0
    return out


def repair_image(depth: np.ndarray, seg: np.ndarray, config: PerceptionConfig, keep_ids=(), ground_ids=()
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One (H, W) image: (depth, segmentation, measured, outlier) after :func:`repair_frame`'s
    steps. Objects are the labels other than 0, ``keep_ids`` and ``ground_ids``; a mask grows over
    0 and the ground only."""
    depth, seg = depth.astype(np.float32).copy(), seg.copy()
    measured = depth > 0
    free = np.isin(seg, [0, *ground_ids])
    skip = [0, *keep_ids, *ground_ids]
    seg = refine_masks(depth, seg, ~np.isin(seg, skip), free, config)
    objects = ~np.isin(seg, skip)
    outlier = objects & measured & _jumps(depth, seg, measured & objects, config.jump_m)
    seg[outlier] = 0
    objects = objects & ~outlier
    known = measured & objects
    for _ in range(config.fill_iterations):
        hole = objects & ~known
        if not hole.any():
            break
        med, count = _object_median(depth, seg, known)
        grow = hole & (count > 0)
        if not grow.any():
            break
        depth[grow] = med[grow]
        known = known | grow
    seg[objects & ~known] = 0  # holes too deep to fill: no depth, so not the object's either
    return depth, seg, measured, outlier


def repair_frame(frame: CameraFrame, keep_ids=(), config: PerceptionConfig = PerceptionConfig(),
                 ground_ids=()) -> CameraFrame:
    """A repaired copy of ``frame`` (the input is not modified). ``keep_ids``: labels left as they
    are (the robot's links); ``ground_ids``: labels that are not objects (the floor, the table).
    The copy's ``measured`` (B, H, W) holds which pixels had depth and ``outliers`` which left a
    mask, for :func:`target_confidence`."""
    out = [repair_image(frame.depth[b], frame.segmentation[b], config, keep_ids, ground_ids)
           for b in range(frame.depth.shape[0])]
    depth, seg, measured, outlier = (np.stack(x) for x in zip(*out))
    return replace(frame, depth=depth, segmentation=seg, measured=measured, outliers=outlier,
                   raw_segmentation=frame.segmentation)


def target_confidence(frame: CameraFrame, target_id: int, b: int = 0) -> dict:
    """How much of the target the hook has to judge on, on a frame from :func:`repair_frame`:
    ``valid`` (the fraction of the segmenter's mask with depth once repaired: measured, or filled
    from the hole's rim), ``inliers`` (the fraction not an outlier), ``confidence`` (their
    product), ``measured`` (the fraction with measured depth, before the fill) and ``pixels``
    (the mask as segmented). Counted over measured depth alone, a shiny white cup's dropouts,
    which the fill closes, kept 7 grasps of 420 episodes for perception (confidence 0.47-0.60),
    in 3 of them where the exact view's correction succeeded."""
    raw = (frame.segmentation if frame.raw_segmentation is None else frame.raw_segmentation)[b] == target_id
    n = int(raw.sum())
    if not n:
        return dict(valid=0.0, inliers=0.0, confidence=0.0, measured=0.0, pixels=0)
    measured = (frame.depth > 0 if frame.measured is None else frame.measured)[b]
    outliers = np.zeros_like(measured) if frame.outliers is None else frame.outliers[b]
    valid, inliers = float((frame.depth[b] > 0)[raw].mean()), 1.0 - float(outliers[raw].mean())
    return dict(valid=round(valid, 4), inliers=round(inliers, 4), confidence=round(valid * inliers, 4),
                measured=round(float(measured[raw].mean()), 4), pixels=n)
