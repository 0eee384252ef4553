"""Visual goal generation (paper section 3.2): the hand-camera image o*_{t(g)} of the jaws at the
chosen contacts, composed from the grasp-time frame o_{t(g)} and the pre-grasp frame o_{t(g)-W}.

The hand camera rides on the hand, so "the jaws at the contacts" means "the camera where it would
be if the TCP stood at the contacts". From the two contacts and the TCP pose at t(g):

1. **Goal pose.** The goal TCP keeps the approach axis of t(g), turns about it until the closing
   axis points along the contact line (the smaller of the two turns; the jaws are symmetric) and
   puts the contacts' midpoint where the pads are in the TCP frame. The goal camera is the t(g)
   camera moved with the TCP.
2. **Background.** The gripper and the object are cut out of o_{t(g)} and the hole is inpainted
   (:mod:`.inpaint`); the depth is filled the same way. By default the restored background is
   then moved by the similarity that its own depth gives under the camera motion
   (``background_motion="reproject"``); the paper keeps it still (``"static"``).
3. **Object.** The object's pixels of each frame are back-projected with their depth and moved
   into the goal camera. ``object_warp="similarity"`` fits them with the paper's rigid image
   transform (rotation, translation and a scale that comes from depth: one 2D similarity, least
   squares) and warps the cut-out by it; ``"depth"`` (the default, measured better in
   docs/goal.md) moves every pixel by its own depth. The t(g) frame is closer and sharper; where
   it does not show the object (under the fingers, past the image border) the pre-grasp frame
   fills in.
4. **Blend.** Background, then the object (feathered alpha), then the gripper layer of o_{t(g)},
   which is rigid in the hand camera, wherever the gripper is nearer the camera than the object.

Inputs that cannot make a goal (contacts outside every frame, off the object, or coinciding; no
object pixels) give ``GoalImage(ok=False, reason=...)``; malformed inputs (wrong shapes, mismatched
sizes) raise ``ValueError`` before any OpenCV call.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ms_graspcorrect.cameras import CameraFrame

from .inpaint import make_inpainter


@dataclass(frozen=True)
class GoalConfig:
    """How a goal image is composed.

    Attributes:
        inpainter: background restoration, ``telea`` / ``ns`` (OpenCV) or ``lama``.
        lama_weights: local TorchScript LaMa file, for ``inpainter="lama"``.
        inpaint_radius: OpenCV inpainting neighbourhood (px).
        hole_dilation: px the gripper and object masks are grown by before inpainting, so that
            their anti-aliased edges are filled too.
        background_motion: ``reproject`` moves the restored background with the camera (from its
            depth), ``static`` keeps it where it is in o_{t(g)} (the paper).
        contact_offset: the contacts' midpoint in the TCP frame (m): the pad frames of panda_v2
            sit 0.5 mm past the TCP along the approach axis (4.55 cm along each finger link).
        feather: Gaussian sigma (px) of the object's alpha edge, softened inward only (outside
            the cut-out there is no object colour to blend); 0 for a hard edge.
        use_pre_frame: fill the object's pixels the t(g) frame lacks from o_{t(g)-W}.
        max_contact_distance: a contact further than this (m) from every object point seen in the
            frames gives no goal.
        min_object_pixels: fewer object pixels than this in a frame and the frame is not used.
        object_warp: how the object moves into the goal camera: ``similarity``, the paper's rigid
            image transform (one rotation, translation and depth-given scale for the whole
            cut-out), or ``depth``, every pixel by its own depth (:func:`warp_by_depth`).
    """

    inpainter: str = "telea"
    lama_weights: str | None = None
    inpaint_radius: float = 3.0
    hole_dilation: int = 2
    background_motion: str = "reproject"
    contact_offset: tuple[float, float, float] = (0.0, 0.0, 0.0005)
    feather: float = 0.7
    use_pre_frame: bool = True
    max_contact_distance: float = 0.02
    min_object_pixels: int = 12
    object_warp: str = "depth"

    def __post_init__(self):
        if self.background_motion not in ("reproject", "static"):
            raise ValueError(f"background_motion must be 'reproject' or 'static'; got {self.background_motion!r}")
        if self.hole_dilation < 0 or self.feather < 0 or self.min_object_pixels < 1:
            raise ValueError("hole_dilation and feather must be >= 0 and min_object_pixels >= 1")
        if self.object_warp not in ("similarity", "depth"):
            raise ValueError(f"object_warp must be 'similarity' or 'depth'; got {self.object_warp!r}")
        if len(self.contact_offset) != 3:
            raise ValueError(f"contact_offset must be (x, y, z); got {self.contact_offset!r}")


@dataclass
class GoalImage:
    """A composed goal image and its intermediate stages (images are (H, W, ...) numpy arrays).

    ``ok`` is false when no goal could be made; ``reason`` says why, and the images are ``None``.
    """

    ok: bool
    reason: str = ""
    rgb: np.ndarray | None = None
    object_mask: np.ndarray | None = None  # bool, object pixels visible in the goal
    background: np.ndarray | None = None  # restored o_{t(g)} background (before moving)
    cutout: np.ndarray | None = None  # RGBA of the object in o_{t(g)}
    goal_tcp: np.ndarray | None = None  # (4, 4) world
    goal_extrinsic: np.ndarray | None = None  # (3, 4) OpenCV world->camera
    sources: list[str] = field(default_factory=list)  # frames that gave object pixels
    seconds: dict[str, float] = field(default_factory=dict)

    def save(self, folder: str | Path) -> Path:
        """Write the stages as PNG (background, cutout, composite) and the rest as goal.json."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for name, img in (("background", self.background), ("composite", self.rgb)):
            if img is not None:
                cv2.imwrite(str(folder / f"{name}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        if self.cutout is not None:
            cv2.imwrite(str(folder / "cutout.png"), cv2.cvtColor(self.cutout, cv2.COLOR_RGBA2BGRA))
        meta = dict(ok=self.ok, reason=self.reason, sources=self.sources, seconds=self.seconds,
                    goal_tcp=None if self.goal_tcp is None else self.goal_tcp.tolist(),
                    goal_extrinsic=None if self.goal_extrinsic is None else self.goal_extrinsic.tolist())
        (folder / "goal.json").write_text(json.dumps(meta, indent=1))
        return folder


def _unbatch(frame: CameraFrame, name: str) -> dict[str, np.ndarray]:
    """Frame fields without the batch axis, checked for shape agreement."""
    f = {k: np.asarray(getattr(frame, k)) for k in ("rgb", "depth", "segmentation", "intrinsic", "extrinsic")}
    if f["rgb"].ndim == 4:
        if f["rgb"].shape[0] != 1:
            raise ValueError(f"{name}: compose one env at a time (frame[b]); got a batch of {f['rgb'].shape[0]}")
        f = {k: v[0] for k, v in f.items()}
    h, w = f["rgb"].shape[:2]
    if f["rgb"].shape != (h, w, 3) or f["rgb"].dtype != np.uint8:
        raise ValueError(f"{name}: rgb must be (H, W, 3) uint8; got {f['rgb'].shape} {f['rgb'].dtype}")
    for k in ("depth", "segmentation"):
        if f[k].shape != (h, w):
            raise ValueError(f"{name}: {k} is {f[k].shape} but rgb is {(h, w)}")
    if f["intrinsic"].shape != (3, 3) or f["extrinsic"].shape != (3, 4):
        raise ValueError(f"{name}: intrinsic must be 3x3 and extrinsic 3x4; got {f['intrinsic'].shape}, "
                         f"{f['extrinsic'].shape}")
    f["depth"] = np.nan_to_num(f["depth"].astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    return f


def _mask(mask, shape, name) -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim == 3 and m.shape[0] == 1:
        m = m[0]
    if m.shape != shape:
        raise ValueError(f"{name} is {m.shape} but the image is {shape}")
    return m.astype(bool)


def _homog(extrinsic: np.ndarray) -> np.ndarray:
    return np.vstack([extrinsic.astype(np.float64), [0.0, 0.0, 0.0, 1.0]])


def back_project(f: dict, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel centres (N, 2) of ``mask`` where depth is valid, and their world points (N, 3)."""
    v, u = np.nonzero(mask & (f["depth"] > 0))
    uv = np.stack([u, v], -1).astype(np.float64) + 0.5
    z = f["depth"][v, u].astype(np.float64)
    k = f["intrinsic"].astype(np.float64)
    cam = np.stack([(uv[:, 0] - k[0, 2]) / k[0, 0] * z, (uv[:, 1] - k[1, 2]) / k[1, 1] * z, z], -1)
    world = (np.linalg.inv(_homog(f["extrinsic"])) @ np.c_[cam, np.ones(len(z))].T).T[:, :3]
    return uv - 0.5, world


def project(intrinsic: np.ndarray, extrinsic: np.ndarray, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) (pixel-index convention) and depths (N,) of world points."""
    cam = (_homog(extrinsic) @ np.c_[world, np.ones(len(world))].T).T[:, :3]
    z = cam[:, 2]
    k = intrinsic.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([k[0, 0] * cam[:, 0] / z + k[0, 2], k[1, 1] * cam[:, 1] / z + k[1, 2]], -1) - 0.5
    return uv, z


def fit_similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares 2D similarity (rotation, uniform scale, translation) ``dst ~ A @ [src; 1]``, 2x3."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    s, d = src - mu_s, dst - mu_d
    var = (s**2).sum() / len(s)
    cov = d.T @ s / len(s)
    u, sig, vt = np.linalg.svd(cov)
    sign = np.diag([1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    r = u @ sign @ vt
    scale = (sig * np.diag(sign)).sum() / max(var, 1e-12)
    return np.c_[scale * r, mu_d - scale * r @ mu_s]


def goal_tcp_pose(contacts: np.ndarray, tcp_world: np.ndarray, contact_offset) -> np.ndarray:
    """The TCP pose (4, 4) whose pads sit on ``contacts`` (2, 3), keeping t(g)'s approach axis."""
    z = tcp_world[:3, 2] / np.linalg.norm(tcp_world[:3, 2])
    y_now = tcp_world[:3, 1]
    d = contacts[1] - contacts[0]
    d = d - d.dot(z) * z
    d = d / np.linalg.norm(d)
    if d.dot(y_now) < 0:  # the jaws are symmetric: take the smaller turn
        d = -d
    x = np.cross(d, z)
    rot = np.stack([x, d, z], -1)
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = contacts.mean(0) - rot @ np.asarray(contact_offset, dtype=np.float64)
    return pose


def warp_by_similarity(rgb, uv, guv, gz, size):
    """The paper's rigid image transform: one least-squares similarity from the object's pixels
    to their goal positions (rotation, translation, scale from depth), applied to the cut-out.

    Returns the warped colours (H, W, 3) float, alpha (H, W) in [0, 1] and goal depth (H, W).
    """
    h, w = size
    a = fit_similarity(uv, guv)
    m = np.zeros(rgb.shape[:2], np.float32)
    zmap = np.zeros(rgb.shape[:2], np.float32)
    m[uv[:, 1].astype(int), uv[:, 0].astype(int)] = 1.0
    zmap[uv[:, 1].astype(int), uv[:, 0].astype(int)] = gz
    wm = cv2.warpAffine(m, a, (w, h), flags=cv2.INTER_LINEAR)
    wz = cv2.warpAffine(zmap, a, (w, h), flags=cv2.INTER_NEAREST)
    # Premultiplied warp, then un-premultiply: the colours at the edge are the object's own.
    wprem = cv2.warpAffine(rgb.astype(np.float32) * m[..., None], a, (w, h), flags=cv2.INTER_LINEAR)
    col = wprem / np.maximum(wm[..., None], 1e-3)
    wz = np.where(wz > 0, wz, np.inf)
    return col, wm, wz


def warp_by_depth(rgb, uv, guv, gz, size):
    """Every object pixel moved on its own by its depth (forward warp with a z-buffer), and the
    pinholes the forward warp leaves closed (3x3) and inpainted. Exact for every surface the source
    frame sees, where one similarity is exact only for a plane parallel to the image.
    """
    h, w = size
    gi = np.round(guv).astype(int)
    ok = (gi[:, 0] >= 0) & (gi[:, 0] < w) & (gi[:, 1] >= 0) & (gi[:, 1] < h)
    gi, z, src = gi[ok], gz[ok], uv[ok].astype(int)
    order = np.argsort(-z)  # far first, so that the nearest point is written last
    gi, z, src = gi[order], z[order], src[order]
    col = np.zeros((h, w, 3), np.uint8)
    zbuf = np.full((h, w), np.inf, np.float32)
    hit = np.zeros((h, w), np.uint8)
    col[gi[:, 1], gi[:, 0]] = rgb[src[:, 1], src[:, 0]]
    zbuf[gi[:, 1], gi[:, 0]] = z
    hit[gi[:, 1], gi[:, 0]] = 1
    closed = cv2.morphologyEx(hit, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    holes = (closed > 0) & (hit == 0)
    col = col.astype(np.float32)
    if holes.any():
        # Each pinhole takes the mean of the object pixels around it (never the empty ones).
        weight = cv2.boxFilter(hit.astype(np.float32), -1, (3, 3), normalize=False)
        mean = cv2.boxFilter(col * hit[..., None], -1, (3, 3), normalize=False) / np.maximum(weight[..., None], 1)
        col[holes] = mean[holes]
        near = cv2.erode(np.where(np.isfinite(zbuf), zbuf, 1e6).astype(np.float32), np.ones((3, 3), np.uint8))
        zbuf = np.where(holes, near, zbuf)
    return col, closed.astype(np.float32), zbuf


class GoalComposer:
    """Compose o*_{t(g)} from o_{t(g)}, o_{t(g)-W}, two contacts and the TCP pose.

    Example::

        composer = GoalComposer()
        goal = composer.compose(frame, contacts, tcp_world, object_mask, gripper_mask, pre_frame=pre)
        if goal.ok:
            goal.save("results/goal")
    """

    def __init__(self, config: GoalConfig | None = None):
        self.config = config or GoalConfig()
        self.inpainter = make_inpainter(self.config.inpainter, self.config.lama_weights, self.config.inpaint_radius)

    def compose(self, frame: CameraFrame, contacts, tcp_world, object_mask, gripper_mask,
                pre_frame: CameraFrame | None = None, pre_object_mask=None) -> GoalImage:
        """The goal image for one env (frames with a batch axis of 1 or none).

        Args:
            frame: the hand-camera frame at t(g) (rgb, depth, intrinsic, extrinsic are used).
            contacts: (2, 3) world positions of the left and right contacts.
            tcp_world: (4, 4) TCP pose in the world at t(g).
            object_mask, gripper_mask: (H, W) masks of the target and of the robot in ``frame``.
            pre_frame, pre_object_mask: o_{t(g)-W} and its target mask (optional).
        """
        c = self.config
        t0 = time.perf_counter()
        f = _unbatch(frame, "frame")
        shape = f["depth"].shape
        obj, grip = _mask(object_mask, shape, "object_mask"), _mask(gripper_mask, shape, "gripper_mask")
        frames = [("t(g)", f, obj)]
        if pre_frame is not None and c.use_pre_frame:
            pf = _unbatch(pre_frame, "pre_frame")
            if pre_object_mask is None:
                raise ValueError("pre_frame needs pre_object_mask")
            frames.append(("t(g)-W", pf, _mask(pre_object_mask, pf["depth"].shape, "pre_object_mask")))
        contacts = np.asarray(contacts, dtype=np.float64)
        tcp_world = np.asarray(tcp_world, dtype=np.float64)
        if contacts.shape != (2, 3):
            raise ValueError(f"contacts must be (2, 3) world points; got shape {contacts.shape}")
        if tcp_world.shape != (4, 4):
            raise ValueError(f"tcp_world must be a 4x4 pose; got shape {tcp_world.shape}")
        if not (np.isfinite(contacts).all() and np.isfinite(tcp_world).all()):
            return GoalImage(False, "contacts or TCP pose are not finite")

        # Which frames see the object, and do the contacts lie on it?
        sources = []
        for name, fr, m in frames:
            uv, world = back_project(fr, m)
            if len(uv) >= c.min_object_pixels:
                sources.append((name, fr, uv, world))
        if not sources:
            return GoalImage(False, f"the object covers fewer than {c.min_object_pixels} pixels with depth in every frame")
        in_view = False
        for _, fr, _, _ in sources:
            uv, z = project(fr["intrinsic"], fr["extrinsic"], contacts)
            h, w = fr["depth"].shape
            in_view |= bool(np.all((z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] < w - 0.5)
                                   & (uv[:, 1] >= -0.5) & (uv[:, 1] < h - 0.5)))
        if not in_view:
            return GoalImage(False, "the contacts project outside every frame that shows the object")
        cloud = np.concatenate([s[3] for s in sources])
        gap = max(np.linalg.norm(cloud - p, axis=1).min() for p in contacts)
        if gap > c.max_contact_distance:
            return GoalImage(False, f"a contact is {100 * gap:.1f} cm from the object (> {100 * c.max_contact_distance:.1f} cm)")
        line = contacts[1] - contacts[0]
        approach = tcp_world[:3, 2] / np.linalg.norm(tcp_world[:3, 2])
        if np.linalg.norm(line - line.dot(approach) * approach) < 1e-3:
            return GoalImage(False, "the two contacts coincide across the approach axis (< 1 mm apart)")

        goal_tcp = goal_tcp_pose(contacts, tcp_world, c.contact_offset)
        e_goal = (_homog(f["extrinsic"]) @ tcp_world @ np.linalg.inv(goal_tcp))[:3]
        k = f["intrinsic"]
        h, w = shape
        t1 = time.perf_counter()

        # Background: remove gripper and object, fill, and move with the camera.
        hole = obj | grip | (f["depth"] <= 0)
        if c.hole_dilation:
            hole = cv2.dilate(hole.astype(np.uint8), np.ones((2 * c.hole_dilation + 1,) * 2, np.uint8)) > 0
        if hole.all():
            return GoalImage(False, "gripper and object cover the whole frame: no background to restore")
        background = self.inpainter(f["rgb"], hole)
        t2 = time.perf_counter()
        moved = background
        if c.background_motion == "reproject":
            bg_depth = cv2.inpaint(f["depth"], hole.astype(np.uint8), c.inpaint_radius, cv2.INPAINT_TELEA)
            uv, world = back_project(dict(f, depth=bg_depth), ~hole)
            guv, _ = project(k, e_goal, world)
            a_bg = fit_similarity(uv, guv)
            moved = cv2.warpAffine(background, a_bg, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            inside = cv2.warpAffine(np.ones((h, w), np.float32), a_bg, (w, h), flags=cv2.INTER_LINEAR)
            revealed = inside < 0.999  # outside the moved image, and its blended border
            if revealed.any():
                moved = cv2.inpaint(moved, revealed.astype(np.uint8), c.inpaint_radius, cv2.INPAINT_TELEA)
        t3 = time.perf_counter()

        # Object: warp each source's cut-out into the goal camera; t(g) over t(g)-W.
        obj_rgb = np.zeros((h, w, 3), np.float32)
        alpha = np.zeros((h, w), np.float32)
        obj_depth = np.full((h, w), np.inf, np.float32)
        warp = warp_by_similarity if c.object_warp == "similarity" else warp_by_depth
        for name, fr, uv, world in reversed(sources):
            guv, gz = project(k, e_goal, world)
            if not np.all(gz > 0):
                return GoalImage(False, f"the object would be behind the goal camera ({name})")
            col, wm, wz = warp(fr["rgb"], uv, guv, gz, (h, w))
            obj_rgb = col * wm[..., None] + obj_rgb * (1 - wm[..., None])
            alpha = wm + alpha * (1 - wm)
            obj_depth = np.where(wm > 0.5, wz, obj_depth)
        if c.feather > 0:
            alpha = np.minimum(alpha, cv2.GaussianBlur(alpha, (0, 0), c.feather))  # soften inward only
        t4 = time.perf_counter()

        # Blend: background, object, then the gripper where it is nearer than the object.
        out = moved.astype(np.float32) * (1 - alpha[..., None]) + obj_rgb * alpha[..., None]
        grip_depth = np.where(f["depth"] > 0, f["depth"], 0.0)
        front = grip & ((alpha < 0.5) | (grip_depth < obj_depth))
        out[front] = f["rgb"][front]
        rgb = np.clip(out.round(), 0, 255).astype(np.uint8)
        cutout = np.dstack([f["rgb"], (obj * 255).astype(np.uint8)])
        t5 = time.perf_counter()
        return GoalImage(
            ok=True, rgb=rgb, object_mask=(alpha >= 0.5) & ~front, background=background, cutout=cutout,
            goal_tcp=goal_tcp, goal_extrinsic=e_goal, sources=[s[0] for s in sources],
            seconds=dict(checks=t1 - t0, inpaint=t2 - t1, background_motion=t3 - t2, object=t4 - t3,
                         blend=t5 - t4, total=t5 - t0),
        )
