"""A realistic-sensing model for the hand camera: what a wrist stereo depth camera and an RGB
segmenter give, in place of the simulator's exact depth and segmentation (docs/sensing.md). Opt-in
(``SensingConfig(mode="realistic")``); ``"exact"`` hands the frame back untouched.

- **Depth**, a stereo camera like the RealSense D405: disparity noise of ``subpixel`` px RMS, so
  the depth RMS error is z^2 * subpixel / (f_px * baseline) (Grunnet-Jepsen et al., "Tuning depth
  cameras for best performance"); at depth edges a dropout or a flying pixel; the stereo shadow
  band beside foreground edges; dropouts on dark and on very bright surfaces; no depth outside
  [min_depth_m, max_depth_m]; quantisation to ``depth_unit_m``. Invalid is 0, as for "no hit".
- **Masks**, as a text-prompted segmenter gives them: a smoothly displaced boundary, small
  holes, bleeding into a touching object, now and then a missed object. ``keep_ids`` (the robot,
  rendered from its model in a real system) keep their exact mask and depth; the table and the
  ground (``ground_ids``) keep their id where no mask grows over them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import cv2
import numpy as np

from ms_graspcorrect.cameras import CameraFrame

MODES = ("exact", "realistic")
#: Std (px) of the Gaussian that smooths the boundary displacement field: a boundary wanders
#: over a few pixels, it does not flicker pixel by pixel.
BOUNDARY_SMOOTH_PX = 3.0
#: Radii (px) a mask hole is drawn from, uniformly.
HOLE_RADIUS_PX = (1.0, 2.0)
#: Rec. 709 luma weights, for the luminance in [0, 1] of the dark and shiny dropouts.
LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)

_PROBABILITIES = ("edge_dropout", "dark_below", "dark_dropout", "shiny_above", "shiny_dropout", "bleed_prob", "miss_prob")
_NON_NEGATIVE = ("subpixel", "min_depth_m", "depth_unit_m", "boundary_px", "holes")
_POSITIVE = ("baseline_m", "max_depth_m", "edge_jump_m")


@dataclass(frozen=True)
class SensingConfig:
    """What the hand camera's frames look like to the hook (defaults and sources: docs/sensing.md).

    Attributes:
        mode: ``"exact"`` (the simulator's frame, the same object) or ``"realistic"``.
        baseline_m, subpixel: stereo baseline (m) and disparity RMS (px).
        min_depth_m, max_depth_m: the range outside which there is no depth (0).
        depth_unit_m: depth quantisation step (0: none).
        edge_jump_m: a 4-neighbour depth jump above this makes a depth edge.
        edge_dropout: probability an edge pixel has no depth; otherwise it flies to a depth
            drawn uniformly between its own and its neighbour's across the jump.
        dark_below, dark_dropout: below this luminance a pixel has no depth with this probability.
        shiny_above, shiny_dropout: the same above this luminance (specular highlights).
        shadow: no depth in the stereo occlusion band left of a foreground edge.
        boundary_px: std (px) of the smooth random displacement of each object's mask boundary.
        holes: expected number of small holes per object mask.
        bleed_px, bleed_prob: a mask grows up to ``bleed_px`` px into a touching object with
            probability ``bleed_prob`` (per touching pair).
        miss_prob: probability an object's mask is missing entirely.
        seed: the model's seed (with the episode's seed and the call count, :class:`Sensor`).
    """

    mode: str = "exact"
    baseline_m: float = 0.018
    subpixel: float = 0.08
    min_depth_m: float = 0.03  # docs/sensing.md: f * B / (126 px of disparity search) is ~1 cm at this camera's f
    max_depth_m: float = 0.5
    depth_unit_m: float = 0.001
    edge_jump_m: float = 0.01
    edge_dropout: float = 0.5
    dark_below: float = 0.05
    dark_dropout: float = 0.5
    shiny_above: float = 0.95
    shiny_dropout: float = 0.5
    shadow: bool = True
    boundary_px: float = 1.0
    holes: float = 0.3
    bleed_px: int = 2
    bleed_prob: float = 0.3
    miss_prob: float = 0.02
    seed: int = 0

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"SensingConfig.mode must be one of {MODES}; got {self.mode!r}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("bleed_px", "seed") and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0):
                raise ValueError(f"SensingConfig.{f.name} must be an integer >= 0; got {v!r}")
            if f.name == "shadow" and not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"SensingConfig.shadow must be a bool; got {v!r}")
            if f.name in _PROBABILITIES + _NON_NEGATIVE + _POSITIVE:
                ok = isinstance(v, (int, float, np.number)) and not isinstance(v, bool) and math.isfinite(v)
                if not ok or v < 0 or (f.name in _POSITIVE and v <= 0) or (f.name in _PROBABILITIES and v > 1):
                    need = "in [0, 1]" if f.name in _PROBABILITIES else "> 0" if f.name in _POSITIVE else ">= 0"
                    raise ValueError(f"SensingConfig.{f.name} must be a finite number {need}; got {v!r}")
        if self.max_depth_m <= self.min_depth_m:
            raise ValueError(f"SensingConfig.max_depth_m ({self.max_depth_m}) must exceed min_depth_m ({self.min_depth_m})")
        if self.dark_below >= self.shiny_above:
            raise ValueError(f"SensingConfig.dark_below ({self.dark_below}) must be below shiny_above ({self.shiny_above})")


def depth_edges(depth: np.ndarray, jump_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) bool: hit pixels whose depth differs from a 4-neighbour's by more than ``jump_m``
    (a neighbour with no hit counts as infinitely far); and (H, W) the depth across the largest
    jump (0 where that neighbour has no hit)."""
    z = np.asarray(depth, np.float32)
    p = np.pad(z, 1, mode="edge")
    best, other = np.full(z.shape, -1.0, np.float32), np.zeros_like(z)
    for nb in (p[:-2, 1:-1], p[2:, 1:-1], p[1:-1, :-2], p[1:-1, 2:]):
        jump = np.where(nb > 0, np.abs(nb - z), np.inf)
        better = jump > best
        best, other = np.where(better, jump, best), np.where(better, nb, other)
    return (z > 0) & (best > jump_m), other


def stereo_shadow(depth: np.ndarray, fx: float, baseline_m: float) -> np.ndarray:
    """(H, W) bool: pixels of the (left, reference) imager's depth that the right imager cannot
    see, a nearer surface to their right hiding them: a band of f*B*(1/z_fg - 1/z_bg) px left of a
    foreground edge. No hit counts as infinitely far."""
    z = np.asarray(depth, np.float64)
    xr = np.arange(z.shape[1]) - np.where(z > 0, fx * baseline_m / np.where(z > 0, z, 1.0), 0.0)
    right = np.minimum.accumulate(xr[:, ::-1], axis=1)[:, ::-1]  # least right-image column from x on
    right = np.concatenate([right[:, 1:], np.full((z.shape[0], 1), np.inf)], 1)
    return (z > 0) & (right < xr)


def noisy_depth(depth: np.ndarray, rgb: np.ndarray, intrinsic: np.ndarray, config: SensingConfig,
                rng: np.random.Generator) -> np.ndarray:
    """(H, W) float32 metres, 0 = invalid: ``depth`` (H, W) as the stereo camera of ``config``
    measures it, with ``rgb`` (H, W, 3) uint8 for the dark and shiny dropouts and the focal length
    (px) of ``intrinsic`` (3, 3) for the disparity."""
    c, z = config, np.asarray(depth, np.float64)
    hit, fb = z > 0, float(intrinsic[0, 0]) * c.baseline_m
    edge, other = depth_edges(depth, c.edge_jump_m)
    u_edge, u_mix, u_lum = rng.random((3,) + z.shape)
    drop = edge & ((u_edge < c.edge_dropout) | (other <= 0))
    z = np.where(edge & ~drop, z + u_mix * (other - z), z)  # flying pixels
    disp = fb / np.where(hit, z, 1.0) + c.subpixel * rng.standard_normal(z.shape)
    out = np.where(hit & (disp > 0), fb / np.where(disp > 0, disp, 1.0), 0.0)
    lum = (np.asarray(rgb, np.float32) @ LUMA) / 255.0
    drop |= ((lum < c.dark_below) & (u_lum < c.dark_dropout)) | ((lum > c.shiny_above) & (u_lum < c.shiny_dropout))
    if c.shadow:
        drop |= stereo_shadow(depth, float(intrinsic[0, 0]), c.baseline_m)
    if c.depth_unit_m > 0:
        out = np.round(out / c.depth_unit_m) * c.depth_unit_m
    out[drop | (out < c.min_depth_m) | (out > c.max_depth_m)] = 0.0
    return out.astype(np.float32)


def smooth_field(rng: np.random.Generator, shape: tuple[int, int], sigma_px: float = BOUNDARY_SMOOTH_PX) -> np.ndarray:
    """(H, W) float32 Gaussian noise of unit std, smoothed by a Gaussian of ``sigma_px``."""
    k = cv2.getGaussianKernel(2 * math.ceil(3 * sigma_px) + 1, sigma_px)
    f = cv2.sepFilter2D(rng.standard_normal(shape).astype(np.float32), -1, k, k, borderType=cv2.BORDER_REFLECT)
    return f / np.float32((k**2).sum())  # the 2-D kernel's L2 norm: the blurred noise's std


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """(H, W) float32 px to ``mask``'s boundary: positive inside, negative outside, 0 on the
    boundary between the pixel centres."""
    m = mask.astype(np.uint8)
    inside = cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(mask, inside - 0.5, 0.5 - outside).astype(np.float32)


def touching_pairs(seg: np.ndarray, ids: Sequence[int], depth: np.ndarray | None, jump_m: float) -> list[tuple[int, int]]:
    """Sorted pairs of ``ids`` with 4-neighbour pixels in ``seg`` whose depths differ by at most
    ``jump_m`` (touching in 3-D, not one in front of the other); ``depth=None``: in the image."""
    pairs = set()
    for sa, sb in (((slice(None), slice(None, -1)), (slice(None), slice(1, None))), ((slice(None, -1),), (slice(1, None),))):
        a, b = seg[sa], seg[sb]
        sel = (a != b) & np.isin(a, ids) & np.isin(b, ids)
        if depth is not None:
            sel &= np.abs(depth[sa] - depth[sb]) <= jump_m
        pairs |= {tuple(sorted(p)) for p in zip(a[sel].tolist(), b[sel].tolist())}
    return sorted(pairs)


def noisy_segmentation(seg: np.ndarray, depth: np.ndarray | None, config: SensingConfig, rng: np.random.Generator,
                       keep_ids: Sequence[int] = (), ground_ids: Sequence[int] = ()) -> np.ndarray:
    """(H, W) int32: ``seg`` (H, W) as a segmenter gives it. An object is an id that is not 0, not
    in ``keep_ids`` and not in ``ground_ids``; pixels an object loses become 0, it may grow over
    background and ground, never over ``keep_ids``; ``depth`` decides which objects touch."""
    c, seg = config, np.asarray(seg)
    out = seg.copy()
    fixed = {int(i) for i in keep_ids} | {int(i) for i in ground_ids}
    objects = [int(i) for i in np.unique(seg) if i != 0 and int(i) not in fixed]
    missed = {i for i in objects if rng.random() < c.miss_prob}
    free = ~np.isin(seg, list(keep_ids) + objects)  # background and ground
    out[np.isin(seg, list(missed))] = 0
    objects = [i for i in objects if i not in missed]
    pad = math.ceil(4 * c.boundary_px) + 1  # how far a boundary may move (4 std)
    for i in objects:
        ys, xs = np.nonzero(seg == i)
        win = (slice(max(ys.min() - pad, 0), ys.max() + pad + 1), slice(max(xs.min() - pad, 0), xs.max() + pad + 1))
        m, o = seg[win] == i, out[win]  # the object's window (a view of out)
        new = (signed_distance(m) + c.boundary_px * smooth_field(rng, m.shape) > 0) & (m | free[win])
        yy, xx = np.indices(m.shape)
        for _ in range(rng.poisson(c.holes)):
            hy, hx = np.nonzero(new)
            if len(hy):
                j, r = rng.integers(len(hy)), rng.uniform(*HOLE_RADIUS_PX)
                new &= (yy - hy[j]) ** 2 + (xx - hx[j]) ** 2 > r * r
        o[m & ~new] = 0
        o[new & ~m] = i
    for a, b in touching_pairs(seg, objects, depth, c.edge_jump_m):
        u, flip, width = rng.random(), rng.random() < 0.5, int(rng.integers(1, max(c.bleed_px, 1) + 1))
        if c.bleed_px > 0 and u < c.bleed_prob:
            src, dst = (b, a) if flip else (a, b)
            near = cv2.distanceTransform((seg != src).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) <= width
            out[near & (seg == dst)] = src
    return out.astype(np.int32)


class Sensor:
    """Applies a :class:`SensingConfig` to the frames the hook sees, reproducibly per episode.

    ``see`` draws from a generator seeded by (``config.seed``, the episode seed of :meth:`reset`,
    the calls to ``see`` since): two sensors reset with the same seed and fed the same frames give
    the same output, whatever ran before.
    """

    def __init__(self, config: SensingConfig, keep_ids: Sequence[int] = (), ground_ids: Sequence[int] = ()):
        self.config = config
        self.keep_ids = sorted({int(i) for i in keep_ids})
        self.ground_ids = sorted({int(i) for i in ground_ids})
        self.reset(0)

    @classmethod
    def for_env(cls, env, config: SensingConfig) -> Sensor:
        """A sensor for ``env``'s scene: the robot's links kept, its table and ground as ground."""
        from ms_graspcorrect.grasp_moment import robot_segmentation_ids

        return cls(config, robot_segmentation_ids(env), ground_segmentation_ids(env))

    def reset(self, seed: int) -> None:
        """Start episode ``seed`` (an integer >= 0): its noise no longer depends on earlier calls."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"Sensor.reset seed must be an integer >= 0; got {seed!r}")
        self._episode, self._calls, self._side = int(seed), 0, {1: 0, 2: 0}

    def see(self, frame: CameraFrame, aside: bool = False, again: bool = False) -> CameraFrame:
        """``frame`` as the modelled camera and segmenter give it (a new frame; ``frame`` itself in
        ``"exact"`` mode). The robot's pixels keep their exact id and depth. ``aside``: from a
        stream of its own (seeded by the episode, the main calls so far and its own count), so that
        extra looks leave the noise of every later main call as it was. ``again``: the same from a
        second side stream (the camera's next frame at the grasp moment, as the hook's eyes take
        it), which leaves the first side stream's noise as it was too."""
        c = self.config
        if c.mode == "exact":
            return frame
        if aside or again:
            stream = 2 if again else 1
            rng = np.random.default_rng([c.seed, self._episode, self._calls, stream, self._side[stream]])
            self._side[stream] += 1
        else:
            rng = np.random.default_rng([c.seed, self._episode, self._calls])
            self._calls += 1
        depth, seg = np.empty_like(frame.depth), np.empty_like(frame.segmentation)
        for b in range(len(frame.depth)):
            depth[b] = noisy_depth(frame.depth[b], frame.rgb[b], frame.intrinsic[b], c, rng)
            keep = np.isin(frame.segmentation[b], self.keep_ids)
            depth[b][keep] = frame.depth[b][keep]
            seg[b] = noisy_segmentation(frame.segmentation[b], frame.depth[b], c, rng, self.keep_ids, self.ground_ids)
        return CameraFrame(rgb=frame.rgb.copy(), depth=depth, segmentation=seg, intrinsic=frame.intrinsic.copy(),
                           extrinsic=frame.extrinsic.copy(), cam2world_gl=frame.cam2world_gl.copy())


def ground_segmentation_ids(env) -> np.ndarray:
    """Segmentation ids of the table and the ground (the ``TableSceneBuilder``'s scene objects;
    else the actors named ``table-workspace`` and ``ground``)."""
    u = env.unwrapped
    scene = getattr(getattr(u, "table_scene", None), "scene_objects", None) or []
    ids = [i for i, o in u.segmentation_id_map.items()
           if any(o is s for s in scene) or getattr(o, "name", None) in ("table-workspace", "ground")]
    return np.asarray(sorted(ids), dtype=np.int32)

