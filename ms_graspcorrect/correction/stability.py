"""The grasp stability model: would a parallel-jaw grasp hold the object seen in one view?

It is computed from one hand-camera frame alone (depth, the target's mask, the camera's pose; the
RGB only for the object's polarity in :mod:`.grasp_prior`): the target's pixels are
back-projected into the world (:class:`ObjectModel`) and expressed in each candidate TCP frame
(x: across the fingers' width, y: the closing axis, z: the approach). The *jaw slab* is the set
of object points the closing pads sweep: ``|x| <= pad half-width``, ``|y| <=`` the jaws' present
half-span, and not below the fingertips. A grasp is **stable** when all of these hold (the record
names the first that fails):

1. ``nothing-between-jaws``: at least ``min_points`` object points lie in the slab;
2. ``jaw-on-object``: neither open finger comes down on the object: its footprint (the pad's
   width, from the jaws' half-span outward by the finger's thickness) holds no more than
   ``max_foot_points`` object points above the fingertips (or half the points a footprint full of
   object would hold, where the view's interior was thinned: a peg seen close up);
3. ``too-wide``: the contacts' width along y (outermost slab points) fits the jaws' span less a
   margin;
4. ``not-antipodal``: at each jaw, the outline's direction at the first touch of each bin across
   the pad (median over the bins the pad touches, corners left out) is turned from the pad by
   at most the friction cone's half-angle atan(mu). mu = 1.15: ManiSkill's Panda fingers are
   made of a "gripper" material of friction 2.0, objects of SAPIEN's default 0.3, and PhysX
   averages the two (a 49 deg cone). Past it the object slides and turns in the closing hand,
   so it ends up in the hand crooked;
5. ``patch-off-object``: each pad's width is covered by the object over at least ``min_patch``
   (the contact patch is on the object, not past its end or its corner), counted over the part
   of the pad the view can tell about (not where a finger or the image's border cuts the
   outline);
6. ``too-shallow``: the pads overlap the object's height (top from the view, bottom at the
   support) by at least ``min_overlap``, and the TCP is at least ``min_tcp_height`` above the
   support;
7. ``off-centre-torque``: the visible centroid is within ``max_lever`` of the object's half-extent
   from the closing line, so that gravity's torque about that line stays small (ManiSkill's
   peg solution grasps at 0.5 of the half-length; a grasp past 0.8 of it swings). Checked only
   when the view is complete (the object neither runs out of the image nor behind the hand):
   a cut-off view's centroid is not the object's.

Everything is vectorised over candidate poses, so :mod:`.grasp_choice` can score hundreds of
them in a few milliseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ms_graspcorrect.detection.geometry import ObjectView

from .noisy_layer import layer_above

REASONS = ("nothing-between-jaws", "jaw-on-object", "too-wide", "not-antipodal", "patch-off-object", "too-shallow",
           "off-centre-torque")


@dataclass(frozen=True)
class StabilityConfig:
    """The model's constants (ManiSkill's Panda hand and materials).

    Attributes:
        pad_half_width: half the finger pad's width along x (m).
        pad_half_length: half the pad's length along the approach (m); the pads' centre is the TCP.
        friction: Coulomb friction coefficient of pad and object; the cone is atan(friction).
            ManiSkill's Panda pads: 2.0, objects: 0.3, PhysX's average combine: 1.15.
        patch_reach_deg: a pad's bin counts as touching when its first contact lies within what a
            face turned this far could reach across the pad (plus 2 mm of pixel noise).
        min_points: object points needed in the jaw slab.
        width_margin: the contacts' width must be this much (m) below the jaws' span.
        min_patch: share of each pad's width the object must cover.
        min_overlap: how much (m) of the pad's length must overlap the object's height.
        max_lever: the visible centroid's distance from the closing line over the object's
            half-extent along x.
        bins: bins across the pad's width for the face fit and the patch.
        support_z: world height of the support surface (the table: 0).
        min_tcp_height: the TCP's least height above the support along the approach (m): the
            fingertips reach about a pad half-length below it.
        round_face_deg: the face criterion's limit for a round object (see :func:`assess`).
        finger_thickness: how far (m) each finger reaches outward from its pad's face.
        finger_clearance: the gap (m) between the open pad and the object a finger's footprint
            starts at (pixels of a face next to the pad stray this far).
        max_foot_points: object points above the fingertips a finger's footprint may hold.
    """

    pad_half_width: float = 0.009
    pad_half_length: float = 0.0095
    friction: float = 1.15
    patch_reach_deg: float = 15.0
    min_points: int = 8
    width_margin: float = 0.003
    min_patch: float = 0.5
    min_overlap: float = 0.006
    max_lever: float = 0.8
    bins: int = 8
    support_z: float = 0.0
    min_tcp_height: float = 0.008
    round_face_deg: float = 50.0
    finger_thickness: float = 0.008
    finger_clearance: float = 0.001
    max_foot_points: int = 2

    @property
    def cone_deg(self) -> float:
        return math.degrees(math.atan(self.friction))


@dataclass
class ObjectModel:
    """The target as one view sees it: world points with their colours; the boundary's points
    carry the outline's local direction in the horizontal plane."""

    points: np.ndarray  # (N, 3) world
    colors: np.ndarray  # (N, 3) float 0-255
    centroid: np.ndarray  # (3,) of all the mask's points
    edge: np.ndarray  # (N,) bool: on the mask's boundary
    tangent: np.ndarray  # (N, 2) unit outline direction (world xy) at boundary points
    straight: np.ndarray  # (N,) bool: the outline is a straight face there (not a corner)
    complete: bool = True  # the whole object is in view: its mask touches neither the image's border nor an occluder
    area: float = 0.0  # m^2 seen along the camera axis: each mask pixel's footprint at its depth
    hidden_edge: np.ndarray | None = None  # (N,) bool: the mask's boundary where a finger or the image's border cuts it
    #: Interior points per m^2 of the layer: fewer than one a pixel where the interior was thinned
    #: to ``max_interior`` points (a peg close up), so a finger's footprint holds fewer of them.
    density: float = math.inf
    #: Seen through imperfect sensing (the view was repaired): the repaired-view rules apply (its
    #: rim test and axes, :mod:`.object_frame`; short gaps in a pad's patch; the second look's fit).
    robust: bool = False

    @classmethod
    def before_grasp(cls, view: ObjectView, segmentation: np.ndarray, robot_ids: np.ndarray, tcp: np.ndarray,
                     config: StabilityConfig | None = None) -> ObjectModel:
        """The model a grasp at ``tcp`` (4, 4) is scored on, from the pre-grasp ``view`` of its
        target: the robot's links (``robot_ids`` in ``segmentation``) are the occluders, and the
        layer is what lies above the fingertips (a pad half-length below the TCP)."""
        c = config or StabilityConfig()
        return cls.from_view(view, occluder=np.isin(segmentation, robot_ids), layer_z=float(tcp[2, 3]) - c.pad_half_length)

    @classmethod
    def from_view(cls, view: ObjectView, occluder: np.ndarray | None = None, layer_z: float = 0.005,
                  max_interior: int = 200, face_radius: float = 0.006) -> ObjectModel:
        """The object's *layer* the jaws can reach: its mask's pixels whose 3D point lies above
        ``layer_z`` (the fingertips' height; below it, edge pixels mixed with the support and a cup's
        inner bottom drop out; on a repaired view :func:`.noisy_layer.layer_above`). The layer's
        boundary pixels, at full resolution, decide where the jaws touch (a cup's inner rim is one of
        them); up to ``max_interior`` of its other pixels give the height. Each boundary point's outline
        direction is the principal axis of the boundary points within ``face_radius`` of it (seen along
        the vertical); where the two axes are of similar size the outline turns there (a corner).
        ``occluder``: (H, W) bool pixels of what may hide the object (the robot's links); a mask
        touching them (in front of the object) or the image's border is incomplete, and its extents
        say nothing of the object's."""
        import cv2

        mask = view.mask & (view.depth > 0)
        if int(mask.sum()) == 0:
            raise ValueError("the target's mask has no pixel with depth: nothing to model")
        ys, xs = np.nonzero(mask)
        pts_all = view.backproject(np.stack([xs, ys], -1).astype(np.float64), view.depth[ys, xs])
        centroid = pts_all.mean(0)
        if view.repaired:  # from the surface near the fingertips, not each pixel's noise (:mod:`.noisy_layer`)
            layer = layer_above(view, mask, ys, xs, pts_all[:, 2], layer_z)
        else:
            layer = np.zeros_like(mask)
            layer[ys, xs] = pts_all[:, 2] >= layer_z
        if not layer.any():
            layer = mask
        l8 = layer.astype(np.uint8)
        edge_px = layer & ~cv2.erode(l8, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE).astype(bool)
        # Outline pixels next to an occluder in front of the object (a finger over its edge) or
        # the image's border are where the view stops, not where the object does: hidden edges.
        front = np.zeros_like(mask)
        if occluder is not None:
            # In front of the object where it meets it: nearer than the object's nearest pixel
            # within 3 px (a global nearest depth missed a finger over a peg's far end, seen
            # obliquely: the peg's near end was nearer than the finger).
            nearest = cv2.erode(np.where(mask, view.depth, np.inf).astype(np.float32), np.ones((7, 7), np.uint8))
            front = occluder & (view.depth > 0) & (view.depth < nearest - 0.003)
        stop = cv2.dilate(front.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        stop[:4], stop[-4:], stop[:, :4], stop[:, -4:] = True, True, True, True  # an outline 3 px from the border may be cut
        hidden_px = edge_px & stop
        edge_px = edge_px & ~stop
        index = -np.ones(mask.shape, int)
        index[ys, xs] = np.arange(len(xs))
        e_idx = index[edge_px]
        h_idx = index[hidden_px]
        interior = layer & ~edge_px & ~hidden_px
        i_idx = index[interior]
        fx, fy = float(view.intrinsic[0, 0]), float(view.intrinsic[1, 1])
        interior_area = float((view.depth[interior].astype(np.float64) ** 2).sum() / (fx * fy))
        density = math.inf
        if len(i_idx) > max_interior:
            i_idx = i_idx[np.linspace(0, len(i_idx) - 1, max_interior).astype(int)]
            density = max_interior / max(interior_area, 1e-9)
        sel = np.r_[e_idx, h_idx, i_idx]
        pts = pts_all[sel]
        edge = np.zeros(len(sel), bool)
        edge[: len(e_idx)] = True
        hidden_edge = np.zeros(len(sel), bool)
        hidden_edge[len(e_idx): len(e_idx) + len(h_idx)] = True
        tangent, straight = np.zeros((len(pts), 2)), np.zeros(len(pts), bool)
        e = pts[edge, :2]
        if len(e) >= 3:
            near = ((e[:, None] - e[None]) ** 2).sum(-1) <= face_radius ** 2
            w = near.astype(np.float64)
            cnt = w.sum(1)
            mu = (w @ e) / cnt[:, None]
            dc = e[None] - mu[:, None]  # (M, M, 2) every point about each neighbourhood's mean
            cov = np.einsum("ij,ijk,ijl->ikl", w, dc, dc) / cnt[:, None, None]
            vals, vecs = np.linalg.eigh(cov)
            tangent[edge] = vecs[:, :, 1]
            ratio = REPAIRED_STRAIGHT_RATIO if view.repaired else STRAIGHT_RATIO
            straight[edge] = (vals[:, 0] <= ratio * np.maximum(vals[:, 1], 1e-12)) & (cnt >= 3)
        ring = view.near_outline(mask) & ~mask
        reach = ring | mask if view.repaired else mask  # exact: the mask itself on the border
        border = reach[0].any() or reach[-1].any() or reach[:, 0].any() or reach[:, -1].any()
        hidden = bool((ring & front).any())  # an occluder next to the mask and in front of the object
        area = float((view.depth[mask].astype(np.float64) ** 2).sum() / (fx * fy))
        ys, xs = ys[sel], xs[sel]
        return cls(pts, view.rgb[ys, xs].astype(np.float64), centroid, edge, tangent, straight,
                   complete=not (border or hidden), area=area, hidden_edge=hidden_edge, density=density,
                   robust=view.repaired)


#: A boundary point is on a straight face where its neighbourhood's minor axis variance is at most
#: this share of the major's (else the outline turns there: a corner) ...
STRAIGHT_RATIO = 0.2
#: ... on a repaired view: a segmenter's boundary wanders by a pixel (1.5 mm at 15 cm), and at 0.2
#: a cup's outline read as corners (45 deg, not antipodal) on most noisy frames; at 0.35
#: StackCups-v2's corrections were found at the same place on 86 of 105 noisy frames against 52
#: (``benchmarks/sensing_choices.py --repaired-straight-ratio``, docs/sensing.md).
REPAIRED_STRAIGHT_RATIO = 0.35
#: On a repaired view, the most bins (of ``StabilityConfig.bins`` across a pad) a gap between two
#: touching bins may span and still count as touched: a thin noisy rim's outline drops a pixel here
#: and there, which left the bins under it empty and its patch short.
REPAIRED_PATCH_GAP = 2
#: On a repaired view, the object's top under a pad is the slab's point of this rank from the top
#: (0: the highest), not the highest: a point 1 mm above PlugCharger-v1's top face (seed 2005,
#: the next ones within 0.1 mm of the exact top) read a shallow grasp's overlap as 6.0 mm, past
#: ``min_overlap``, where the exact view read 5.0 and corrected it.
REPAIRED_TOP_RANK = 2


def _fill_gaps(touch: np.ndarray, longest: int) -> np.ndarray:
    """(K, B) bool ``touch`` with each run of at most ``longest`` False bins between two True ones set."""
    out = touch.copy()
    for g, j in ((g, j) for g in range(1, longest + 1) for j in range(1, touch.shape[1] - g)):
        out[:, j:j + g] |= (touch[:, j - 1] & touch[:, j + g] & ~touch[:, j:j + g].any(1))[:, None]
    return out


@dataclass
class Assessment:
    """Per candidate pose: stable or not, the first failing criterion, and the measured features."""

    stable: np.ndarray  # (K,) bool
    reason: list  # (K,) "" when stable, else one of REASONS
    width: np.ndarray  # (K,) m
    face_deg: np.ndarray  # (K,) worse jaw's face turn
    patch: np.ndarray  # (K,) worse jaw's covered share of the pad
    overlap: np.ndarray  # (K,) m
    lever: np.ndarray  # (K,) centroid distance from the closing line / half-extent along x
    points: np.ndarray  # (K,) slab points

    def summary(self, k: int = 0) -> dict:
        """The features of candidate ``k`` for a record."""
        return dict(stable=bool(self.stable[k]), reason=self.reason[k], width_mm=round(float(self.width[k]) * 1000, 1),
                    face_deg=round(float(self.face_deg[k]), 1), patch=round(float(self.patch[k]), 2),
                    overlap_mm=round(float(self.overlap[k]) * 1000, 1), lever=round(float(self.lever[k]), 2),
                    slab_points=int(self.points[k]))


def assess(model: ObjectModel, poses: np.ndarray, half_span: float,
           config: StabilityConfig | None = None, round_object: bool = False) -> Assessment:
    """Score TCP ``poses`` (K, 4, 4), world, for jaws open to ``half_span`` (m, each side).

    A ``round_object`` (a cylinder seen along its axis) is let slide: closing off its centre
    pushes it to the jaws' centre rather than turning it in the hand, so its contacts may lie up
    to ``round_face_deg`` from the pad before the grasp counts as not antipodal."""
    c = config or StabilityConfig()
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    rot, pos = poses[:, :3, :3], poses[:, :3, 3]
    # (K, N, 3) object points in each TCP frame (float32: the search scores ~1000 poses at once).
    pts = model.points.astype(np.float32)
    q = np.matmul(pts[None] - pos[:, None].astype(np.float32), rot.astype(np.float32))  # 8x einsum's speed
    qx, qy, qz = q[..., 0], q[..., 1], q[..., 2]
    # Boundary points count at any height (the layer's outline stands for the face above it);
    # interior points only above the fingertips.
    slab = (np.abs(qx) <= c.pad_half_width) & (np.abs(qy) <= half_span) & ((qz <= c.pad_half_length) | model.edge[None])
    n = slab.sum(1)
    inf = np.inf
    # The jaws' first touches: the outline's (boundary points') extremes in the slab; the
    # interior points only count for the height (a side face's pixels can stray past the outline).
    edge_slab = slab & model.edge[None]
    y_lo = np.where(edge_slab, qy, inf).min(1)
    y_hi = np.where(edge_slab, qy, -inf).max(1)
    n = np.where(edge_slab.any(1), n, 0)
    width = np.where(n > 0, y_hi - y_lo, 0.0)

    # Each jaw's face: the extreme y per bin across the pad, a line fitted through them.
    edges = np.linspace(-c.pad_half_width, c.pad_half_width, c.bins + 1)
    lo_b = np.full((len(poses), c.bins), inf)
    hi_b = np.full((len(poses), c.bins), -inf)
    lo_i = np.zeros((len(poses), c.bins), int)
    hi_i = np.zeros((len(poses), c.bins), int)
    # Over the outline's points only (the others never count here): the same extremes, and the
    # first index of each, as over all points, in half the work.
    e_at = np.flatnonzero(model.edge)
    e_slab, e_x, e_y = edge_slab[:, e_at], qx[:, e_at], qy[:, e_at]
    for j in range(c.bins if len(e_at) else 0):
        inb = e_slab & (e_x >= edges[j]) & (e_x <= edges[j + 1])
        lo_v, hi_v = np.where(inb, e_y, inf), np.where(inb, e_y, -inf)
        lo_k, hi_k = lo_v.argmin(1), hi_v.argmax(1)
        lo_i[:, j], hi_i[:, j] = e_at[lo_k], e_at[hi_k]
        lo_b[:, j] = np.take_along_axis(lo_v, lo_k[:, None], 1)[:, 0]
        hi_b[:, j] = np.take_along_axis(hi_v, hi_k[:, None], 1)[:, 0]
    occupied = np.isfinite(lo_b)
    lo_b, hi_b = np.where(occupied, lo_b, 0.0), np.where(occupied, hi_b, 0.0)
    # The bins the pad touches: their extreme lies within what a face turned by patch_reach_deg
    # could reach across the pad (plus 2 mm of pixel noise) from the first contact. The others
    # hang past the object's end or corner.
    reach = 2 * c.pad_half_width * math.tan(math.radians(c.patch_reach_deg)) + 0.002
    face_lo = occupied & (lo_b - y_lo[:, None] <= reach)
    face_hi = occupied & (y_hi[:, None] - hi_b <= reach)
    # The face's turn where each jaw touches: the median, over the touching bins, of the
    # outline's direction at each bin's first-touch point against the pad's direction (the
    # TCP's x), seen along the vertical; bins whose first touch is a corner are left out, and a
    # jaw that touches corners only counts as 45 deg.
    x_dir = rot[:, :2, 0].astype(np.float64)
    x_dir /= np.maximum(np.linalg.norm(x_dir, axis=1, keepdims=True), 1e-9)
    face_deg = np.zeros(len(poses))
    for idx, use in ((lo_i, face_lo), (hi_i, face_hi)):
        t = model.tangent[idx]  # (K, bins, 2)
        ang = np.degrees(np.arccos(np.clip(np.abs((t * x_dir[:, None]).sum(-1)), 0, 1)))
        flat = use & model.straight[idx]
        nf = flat.sum(1)
        med = np.sort(np.where(flat, ang, np.inf), axis=1)[np.arange(len(poses)), np.maximum(nf - 1, 0) // 2]
        face_deg = np.maximum(face_deg, np.where(nf > 0, med, np.where(use.any(1), 45.0, 90.0)))
    # The patch: the share of the pad's bins touched, among the bins the view can tell about (a
    # bin holding a hidden edge, where a finger or the image's border cuts the outline, cannot).
    unknown = np.zeros((len(poses), c.bins), bool)
    if model.hidden_edge is not None and model.hidden_edge.any():
        h_at = np.flatnonzero(model.hidden_edge)
        h_x, h_y = qx[:, h_at], qy[:, h_at]
        hid = (np.abs(h_x) <= c.pad_half_width) & (np.abs(h_y) <= half_span)
        for j in range(c.bins):
            unknown[:, j] = (hid & (h_x >= edges[j]) & (h_x <= edges[j + 1])).any(1)
    # On a cut-off view a finger can also hide one side's outline inside the image: there the
    # object's top (its interior points) reaches past the bin's first outline point on that side
    # by more than a face could, so that side cannot tell about the bin either.
    unknown_lo, unknown_hi = unknown.copy(), unknown.copy()
    if not model.complete:
        i_at = np.flatnonzero(~model.edge)
        i_x, i_y = qx[:, i_at], qy[:, i_at]
        inner = slab[:, i_at] & (qz[:, i_at] <= c.pad_half_length)
        for j in range(c.bins):
            inb = inner & (i_x >= edges[j]) & (i_x <= edges[j + 1])
            in_lo, in_hi = np.where(inb, i_y, inf).min(1, initial=inf), np.where(inb, i_y, -inf).max(1, initial=-inf)
            unknown_lo[:, j] |= inb.any(1) & (in_lo < np.where(occupied[:, j], lo_b[:, j], inf) - reach)
            unknown_hi[:, j] |= inb.any(1) & (in_hi > np.where(occupied[:, j], hi_b[:, j], -inf) + reach)
    if model.robust:  # a noisy outline's dropouts are not the object's end: short gaps count as covered
        face_lo, face_hi = _fill_gaps(face_lo, REPAIRED_PATCH_GAP), _fill_gaps(face_hi, REPAIRED_PATCH_GAP)
    shares = []
    for face, unk in ((face_lo, unknown_lo), (face_hi, unknown_hi)):
        known = np.maximum(c.bins - unk.sum(1), 0)
        shares.append(np.where(known > 0, (face & ~unk).sum(1) / np.maximum(known, 1), 1.0))
    patch = np.minimum(*shares)

    # Height overlap of the pads with the object, along the approach.
    tip = c.pad_half_length
    slab_z = np.where(slab, qz, inf)
    top = slab_z.min(1)  # the highest slab point (the approach points down)
    if model.robust and qz.shape[1] > REPAIRED_TOP_RANK:  # a flying point or two above the top face
        ranked = np.partition(slab_z, REPAIRED_TOP_RANK, axis=1)[:, REPAIRED_TOP_RANK]
        top = np.where(np.isfinite(ranked), ranked, top)
    down = -rot[:, 2, 2]  # how vertical the approach is
    support_q = np.where(down > 0.5, (pos[:, 2] - c.support_z) / np.maximum(down, 1e-6), inf)
    overlap = np.minimum(tip, support_q) - np.maximum(-tip, top)
    overlap = np.where(n > 0, overlap, 0.0)
    tips_clear = support_q >= c.min_tcp_height

    # Lever: the visible centroid's distance from the closing line, over the object's half-extent along x.
    cq = np.matmul((model.centroid[None] - pos)[:, None], rot)[:, 0]
    half_x = np.maximum((qx.max(1) - qx.min(1)) / 2, 1e-3)
    lever = np.abs(cq[:, 0]) / half_x

    cone = c.round_face_deg if round_object else c.cone_deg
    # Where each open finger comes down (its pad at y = +-half_span, its body outward of it): object
    # material there, above the fingertips, is landed on, not closed on (a finger on a ring's wall
    # while the jaws straddle its hole; the slab's outermost outline is then the hole's edge).
    ay = np.abs(qy)
    foot = ((np.abs(qx) <= c.pad_half_width) & (ay >= half_span + c.finger_clearance)
            & (ay <= half_span + c.finger_thickness) & (qz <= c.pad_half_length))
    # On a thinned interior a footprint full of object holds only density x area points: then half
    # of that is landed on (a peg close up: 2.5 points in a whole footprint).
    foot_area = 2 * c.pad_half_width * (c.finger_thickness - c.finger_clearance)
    most = min(float(c.max_foot_points), 0.5 * model.density * foot_area)
    landed = np.maximum((foot & (qy > 0)).sum(1), (foot & (qy < 0)).sum(1)) > most

    checks = [n >= c.min_points, ~landed, width <= 2 * half_span - c.width_margin, face_deg <= cone,
              patch >= c.min_patch, (overlap >= c.min_overlap) & tips_clear,
              (lever <= c.max_lever) | (not model.complete)]  # a cut-off view's centroid is not the object's
    passed = np.stack(np.broadcast_arrays(*checks))  # (criteria, K)
    stable = passed.all(0)
    first = np.where(stable, len(checks), (~passed).argmax(0))  # the first criterion each pose fails
    reason = np.array([*REASONS[:len(checks)], ""], dtype=object)[first].tolist()
    return Assessment(stable, reason, width, face_deg, patch, overlap, lever, n)
