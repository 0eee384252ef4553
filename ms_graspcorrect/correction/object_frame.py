"""The object's frame in the horizontal plane, from one view's points (:class:`ObjectFrame`).

The frame comes from perception only: the sides of the minimum-area rectangle of the visible
points seen along the approach (principal axes are arbitrary for a square's points), or, for a
shape of faces at right angles whose rectangle is turned from its faces (a cross), its faces; for
a round body whose outline runs on a circle (a cup, a cylinder, a mug's body) that circle, fitted
to its rim, with a mug's handle as its axis and polarity. It has the object's extents, its
symmetry (round, square: 90 deg, elongated: 180 deg) and, where the long axis' two ends differ
in width (a charger's base and pins) or in brightness (a peg's coloured head), its polarity. On a view that cuts the object off, it also
says which ends of the long axis are the object's own (:attr:`ObjectFrame.ends`): a peg's visible
end places a grasp along it even where its other end runs out of the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .stability import ObjectModel

#: An outline whose second moments are this close to equal (the larger over the smaller) has no
#: long axis of its own: only a 90 deg symmetry (a square's, a cross's, a square ring's) gives it
#: axes.
ISOTROPIC = 1.2
#: ... which it has when it overlaps itself turned 90 deg by at least this (intersection over
#: union, of their convex hulls): about 1 for a square, a cross, a square ring, 0.58 for a
#: triangle, 0.82 for a five-pointed star's hull (a pentagon; tests/correction/test_object_frame_axes.py).
AXES_OVERLAP = 0.8

@dataclass
class ObjectFrame:
    """The object's frame in the horizontal plane, from its visible points."""

    center: np.ndarray  # (2,) world xy: the centre of the extents along the axes
    major: np.ndarray  # (2,) unit; toward the brighter end when ``polarity`` is set
    extents: np.ndarray  # (2,) full extents along major and minor (m)
    period_deg: float | None  # yaw symmetry: None (round), 90 (square), 180 (elongated)
    polarity: bool
    #: The centre and size come from a circle fitted to a round object's visible rim, so they hold
    #: (and offsets from the centre can be measured) on a view that does not show the whole object
    #: (a finger over a cup's edge).
    circle: bool = False
    #: (N, 2) world xy of the points the frame was fitted on (its extents along any direction).
    points: np.ndarray | None = None
    #: Fitted on a view that saw the whole object (o_t(g)-W, or an earlier frame: :mod:`.wide_view`),
    #: so offsets from its centre can be measured.
    whole: bool = False

    #: Whether each end of the long axis (its dark end, then its bright end: -major, +major) is the
    #: object's own end and not where the view stops (a finger, the image's border); elongated
    #: frames only, else ``(False, False)``.
    ends: tuple[bool, bool] = (False, False)
    #: (2,) where those ends lie along ``major``, from ``center`` (m).
    span: tuple[float, float] = (0.0, 0.0)
    #: Whether the axes are the object's: False for a whole outline whose points spread alike
    #: every way and that is not itself turned 90 deg (a triangle's: :func:`rotation_overlap`
    #: under :data:`AXES_OVERLAP`), whose rectangle's sides are one of several alike; a grasp's yaw
    #: against them says nothing of the object. Not measured on a repaired view (imperfect
    #: sensing): its outline's symmetry is the noise's as much as the object's.
    axes_known: bool = True
    #: How many frames' readings it combines (on noisy views, :mod:`.wide_view`): the rims a vote
    #: took it from (:func:`~.wide_view.voted_frame`), the views a pooled centre is the mean of
    #: (:func:`~.wide_view.pooled`); 1: one view's.
    views: int = 1
    #: How much larger than its outline the object is known to be (its size in the task's
    #: demonstrations over the outline's, on a noisy view whose mask lost its boundary:
    #: :meth:`~.grasp_prior.GraspPrior.sized`); :meth:`half_extent` is the outline's times this.
    scale: float = 1.0

    def from_ends(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K,) distance (m) along the long axis from the dark end and from the bright end to
        each point ``xy`` (K, 2), positive into the object; NaN where that end is not seen (or the
        frame has no polarity: its two ends cannot be told apart)."""
        t = (np.asarray(xy, dtype=np.float64).reshape(-1, 2) - self.center) @ self.major
        nan = np.full(len(t), np.nan)
        ok = self.polarity and self.period_deg == 180.0
        dark = t - self.span[0] if ok and self.ends[0] else nan
        bright = self.span[1] - t if ok and self.ends[1] else nan
        return dark, bright

    @property
    def measurable(self) -> bool:
        """Offsets from the centre mean something: a whole view, or a rim fitted to a round object."""
        return self.whole or self.circle

    @classmethod
    def from_model(cls, model: ObjectModel, brightness_gap: float = 8.0, axes_deg: float | None = None) -> ObjectFrame:
        """The frame of ``model``'s points; ``axes_deg``: the angle (deg, mod 90) of its axes when
        known from another view (else from the points: their minimum-area rectangle, their faces)."""
        import cv2

        xy = model.points[:, :2]
        # The minimum-area rectangle of the points seen along the approach: its sides are the
        # object's axes (principal axes are arbitrary for a square's points).
        (cx, cy), (w, h), ang = cv2.minAreaRect(xy.astype(np.float32))
        axes = axes_deg if axes_deg is not None else _face_axes(model, ang)
        if axes is None and model.robust:
            axes = _tangent_axes(model)
        if axes is not None:
            # A non-convex outline of straight faces at right angles (a cross): its faces are
            # its axes. Its minimum-area rectangle is not: a cross's is turned 45 deg.
            ang = axes
            u = np.array([np.cos(np.radians(ang)), np.sin(np.radians(ang))])
            v = np.array([-u[1], u[0]])
            pu, pv = xy @ u, xy @ v
            w, h = float(np.ptp(pu)), float(np.ptp(pv))
            c = u * (pu.max() + pu.min()) / 2 + v * (pv.max() + pv.min()) / 2
            cx, cy = float(c[0]), float(c[1])
        if w < h:
            w, h, ang = h, w, ang + 90.0
        major = np.array([np.cos(np.radians(ang)), np.sin(np.radians(ang))])
        center, extents = np.array([cx, cy], dtype=np.float64), np.array([w, h], dtype=np.float64)
        aspect = extents[0] / max(extents[1], 1e-4)
        # Round: a disc's outer outline keeps one distance from the centre (a square's corners
        # reach 1.41 times its sides' middles) and it fills its convex hull (a cross does not).
        r = np.linalg.norm(xy - center, axis=1)
        outer = r[model.edge] if model.edge.any() else r
        outer = outer[outer >= 0.7 * outer.max()]
        spread = float(outer.std() / max(outer.mean(), 1e-6))
        try:
            hull = cv2.contourArea(cv2.convexHull(xy.astype(np.float32)))
        except cv2.error:
            hull = 0.0
        solid = model.area / hull if hull > 0 else 0.0
        roundish = aspect < 1.15 and spread < 0.06 and solid > 0.85
        period = None if roundish else (90.0 if aspect < 1.15 else 180.0)
        # A round body's visible rim gives its centre and size: on a cut-off view (a finger over a
        # cup's edge), where the extents are those of a part, and on a mug, whose rectangle takes in
        # the handle.
        rim = _rim_circle(model)
        handle = _handle_direction(model, *rim) if rim is not None else None
        if rim is not None:
            period = None if handle is None else 180.0
        polarity = False
        if period == 180.0 and rim is None:
            major, polarity = _polarity(model, center, major, brightness_gap)
        circle = rim is not None
        if circle:
            center, extents = rim[0], np.array([2 * rim[1], 2 * rim[1]])
        if handle is not None:  # a mug: its axis points to the handle, which tells its two ends apart
            major, polarity = handle, True
        ends, span = (False, False), (0.0, 0.0)
        if period == 180.0 and not circle:
            t = (xy - center) @ major
            span = (float(t.min()), float(t.max()))
            ends = own_ends(model, t, reach=max(0.004, extents[1] / 2))
        return cls(center, major, extents, period, polarity, circle, points=xy.astype(np.float64), whole=model.complete,
                   ends=ends, span=span,
                   axes_known=period is None or not model.complete or model.robust or _has_axes(xy))

    def half_extent(self, direction: np.ndarray, model: ObjectModel | None = None) -> np.ndarray:
        """(K,) half the extent, along each unit xy ``direction`` (K, 2), of the points the frame
        was fitted on (else ``model``'s; a fitted rim's radius for a ``circle`` frame), times
        :attr:`scale`."""
        if self.circle:
            return np.full(len(direction), self.scale * self.extents[0] / 2)
        xy = self.points if self.points is not None else model.points[:, :2]
        proj = (xy - self.center) @ direction.T  # (N, K)
        return self.scale * np.maximum((proj.max(0) - proj.min(0)) / 2, 1e-3)

    @property
    def size(self) -> float:
        """The outline's size (m): the geometric mean of its extents (a rim's diameter)."""
        return float(np.sqrt(max(self.extents[0], 0.0) * max(self.extents[1], 0.0)))


def _rim_circle(model: ObjectModel, min_points: int = 20, band: float = 0.05, max_gap_deg: float = 25.0,
                min_arc_deg: float = 180.0, max_beyond: float = 0.5) -> tuple[np.ndarray, float] | None:
    """(centre (2,), radius) of a round object's outer rim from its visible outline, or ``None``.

    A circle is fitted to the outline's points (algebraically), again to those not past 1.15 times
    their median distance from it (a mug's handle drops out), and again to those within ``band`` of
    the outer radius (the 85th percentile: a cup's inner rim drops out). The result is used only when
    those rim points run on continuously (no gap over ``max_gap_deg`` but the two largest: where
    the image's border or a finger cuts the rim) over at least ``min_arc_deg``; a box's outline
    meets such a circle only at its corners, and a handle or a straight side leaves it. On a repaired
    view (``model.robust``) a real camera's ragged outline can run on around a square's inscribed
    circle: there the circle is also refused when more than ``max_beyond`` of the outline on or
    outside it lies beyond it (a square's corners: 55-63 % on InsertPeg-v2's ring; a mug with its
    handle: up to 44 % on PlaceCups-v2)."""

    def fit(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = np.c_[2 * xy, np.ones(len(xy))]
        sol, *_ = np.linalg.lstsq(a, (xy ** 2).sum(1), rcond=None)
        return sol[:2], np.linalg.norm(xy - sol[:2], axis=1)

    xy = model.points[model.edge, :2].astype(np.float64)
    if len(xy) < min_points:
        return None
    center, d = fit(xy)
    inside = d <= 1.15 * np.median(d)  # a handle's outline is not the rim
    if inside.sum() >= min_points:
        center, _ = fit(xy[inside])
        d = np.linalg.norm(xy - center, axis=1)
    else:
        inside = np.ones(len(xy), bool)
    outer = np.percentile(d[inside], 85)
    rim = inside & (np.abs(d - outer) <= band * outer)
    if rim.sum() < min_points:
        return None
    center, d_rim = fit(xy[rim])
    radius = float(np.median(d_rim))
    d = np.linalg.norm(xy - center, axis=1)
    on = np.abs(d - radius) <= band * radius
    if radius <= 0 or on.sum() < min_points:
        return None
    outer = d >= (1 - band) * radius
    if model.robust:
        beyond = d > (1 + band) * radius
        if beyond[outer].mean() > max_beyond and not _one_sided(xy[beyond] - center):
            return None  # a noisy square's inscribed circle: its corners' outline runs on beyond it, all round
        max_gap_deg, min_arc_deg = REPAIRED_RIM_GAP_DEG, REPAIRED_RIM_ARC_DEG
    ang = np.sort(np.degrees(np.arctan2(xy[on, 1] - center[1], xy[on, 0] - center[0])))
    gaps = np.sort(np.diff(np.r_[ang, ang[0] + 360.0]))[::-1]
    if len(gaps) < 3 or gaps[2] > max_gap_deg or 360.0 - gaps[0] - gaps[1] < min_arc_deg:
        return None
    return center, radius


#: On a repaired view a rim's outline has dropouts (shiny glaze, a wandering mask): its third
#: largest gap may reach this (deg) and its arc be this short. At the exact view's 25 and 180 the
#: rim was lost on 22 of 108 noisy PlaceCups-v2 frames whose exact view found it (13 on the gap,
#: 3 on the arc, 6 on a handle read as corners).
REPAIRED_RIM_GAP_DEG = 40.0
REPAIRED_RIM_ARC_DEG = 150.0


def _one_sided(xy: np.ndarray, max_spread_deg: float = 30.0) -> bool:
    """Whether directions ``xy`` (N, 2) from a centre cluster on one side (circular standard
    deviation at most ``max_spread_deg``): a mug's handle, not a square's four corners."""
    if len(xy) == 0:
        return True
    u = xy / np.maximum(np.linalg.norm(xy, axis=1, keepdims=True), 1e-9)
    r = float(np.linalg.norm(u.mean(0)))
    return r > 0 and math.degrees(math.sqrt(max(-2 * math.log(min(r, 1.0)), 0.0))) <= max_spread_deg


def _handle_direction(model: ObjectModel, center: np.ndarray, radius: float, beyond: float = 1.2,
                      min_points: int = 6, max_spread_deg: float = 30.0) -> np.ndarray | None:
    """(2,) unit xy direction from a round body's centre to its handle, or ``None``.

    A handle is a part of the outline that reaches past ``beyond`` times the rim's radius, on one
    side: at least ``min_points`` outline points there, within ``max_spread_deg`` (circular standard
    deviation) of their mean direction."""
    xy = model.points[model.edge, :2].astype(np.float64) - center
    d = np.linalg.norm(xy, axis=1)
    out = xy[d > beyond * radius] / d[d > beyond * radius, None]
    if len(out) < min_points or not _one_sided(out, max_spread_deg):
        return None
    mean = out.mean(0)
    return mean / np.linalg.norm(mean)


def _has_axes(xy: np.ndarray) -> bool:
    """Whether a whole outline's points ``xy`` have axes of their own (:attr:`ObjectFrame.axes_known`)."""
    if len(xy) < 10:
        return True
    ev = np.linalg.eigvalsh(np.cov((xy - xy.mean(0)).T))
    return bool(ev[1] > ISOTROPIC * max(ev[0], 1e-12) or rotation_overlap(xy, 90.0) >= AXES_OVERLAP)


def rotation_overlap(xy: np.ndarray, deg: float, cell: float = 0.0005) -> float:
    """Intersection over union of the convex hull of the points ``xy`` (N, 2) with itself turned
    ``deg`` about its centroid, drawn on a ``cell`` grid: 1 for an outline of that symmetry. The
    hull, not the points: a finger over the object or a hole in it does not count."""
    import cv2

    hull = cv2.convexHull(xy.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    m = cv2.moments(hull.astype(np.float32))
    if len(hull) < 3 or m["m00"] <= 0:
        return 1.0
    c, a = np.array([m["m10"], m["m01"]]) / m["m00"], math.radians(deg)
    turned = (hull - c) @ np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]).T + c
    reach = float(np.abs(np.r_[hull, turned] - c).max()) + 2 * cell
    n = int(math.ceil(2 * reach / cell)) + 1
    one, two = (cv2.fillPoly(np.zeros((n, n), np.uint8), [np.round((p - c + reach) / cell).astype(np.int32)], 1)
                for p in (hull, turned))
    return float((one & two).sum() / max(int((one | two).sum()), 1))


def outline_solidity(xy: np.ndarray, cell: float = 0.001, close_px: int = 3) -> float:
    """The area inside the outer outline of points ``xy`` (N, 2) over their convex hull's: about
    1 for a convex outline, holes included (a square ring's), 0.7 for a plus shape. The points are
    drawn on a ``cell`` grid and closed over ``close_px`` cells (back-projected pixels are sparse)."""
    import cv2

    if len(xy) < 3:
        return 1.0
    ij = np.floor((xy - xy.min(0)) / cell).astype(np.int32) + close_px + 1
    img = np.zeros((int(ij[:, 1].max()) + close_px + 2, int(ij[:, 0].max()) + close_px + 2), np.uint8)
    img[ij[:, 1], ij[:, 0]] = 255
    img = cv2.morphologyEx(img, cv2.MORPH_CLOSE, np.ones((2 * close_px + 1, 2 * close_px + 1), np.uint8))
    contours, _ = cv2.findContours(img, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return 1.0
    outline = max(contours, key=cv2.contourArea)
    hull = cv2.contourArea(cv2.convexHull(outline))
    return float(cv2.contourArea(outline) / hull) if hull > 0 else 1.0


def _face_axes(model: ObjectModel, rect_deg: float, min_gain: float = 1.3, bin_m: float = 0.001,
               max_solidity: float = 0.85) -> float | None:
    """The angle (deg, mod 90) of the outline's faces when they are not the minimum-area
    rectangle's sides (``rect_deg``), else ``None``. Only for an outline that is not convex (its
    area under ``max_solidity`` of its hull's: :func:`outline_solidity`): a convex one's faces are
    its rectangle's sides. On InsertPeg-v2 a square ring's outline, with a finger over a part of it,
    piled up 31 deg from its sides on 2 of 12 views, and its re-grasps were turned as far.

    Seen in its own frame, a shape of faces at right angles has its outline's points on few lines
    of constant x or y. The turn (0.5 deg steps) at which the outline's coordinates pile up most
    on a ``bin_m`` grid is taken when they pile up ``min_gain`` times more than along the
    rectangle's sides: a cross, whose minimum-area rectangle is turned 45 deg from its arms. A
    box's faces are its rectangle's sides; a round outline piles up nowhere."""
    edge = model.points[model.edge, :2].astype(np.float64)
    if len(edge) < 12 or outline_solidity(model.points[:, :2]) > max_solidity:
        return None

    def piles(deg: np.ndarray) -> np.ndarray:
        r = np.radians(deg)
        u = np.stack([np.cos(r), np.sin(r)], -1)
        out = np.zeros(len(r))
        for axis in (u, np.stack([-u[:, 1], u[:, 0]], -1)):
            bins = np.floor((edge @ axis.T) / bin_m).astype(np.int64)
            bins -= bins.min(0)
            out += [float((np.bincount(bins[:, k]) ** 2).sum()) for k in range(len(r))]
        return out

    turns = np.arange(0.0, 90.0, 0.5)
    score = piles(turns)
    best = int(np.argmax(score))
    if score[best] < min_gain * float(piles(np.array([rect_deg]))[0]):
        return None
    return float(turns[best])


def _tangent_axes(model: ObjectModel, window_deg: float = 10.0, min_share: float = 0.5) -> float | None:
    """On a repaired view: the angle (deg, in (-45, 45], a turn mod 90) its straight faces run at,
    or ``None`` where too few of them agree (under ``min_share`` of the straight outline within
    ``window_deg`` of the commonest direction: a round outline). The commonest direction (mod 90)
    is found on a 1 deg histogram smoothed over +-``window_deg`` / 2, then refined by the circular
    mean of the directions within ``window_deg`` of it, so a straight bleed off one side does not
    pull it. A noisy earlier frame, seen from higher up, tipped a square ring's minimum-area
    rectangle 12-33 deg off its sides (9 of 30 InsertPeg-v2 choices; the ring must go on within
    9 deg)."""
    t = model.tangent[model.edge & model.straight]
    if len(t) < 12:
        return None
    deg = np.mod(np.degrees(np.arctan2(t[:, 1], t[:, 0])), 90.0)
    hist = np.bincount(np.floor(deg).astype(int) % 90, minlength=90).astype(np.float64)
    half = int(window_deg // 2)
    smooth = sum(np.roll(hist, k) for k in range(-half, half + 1))
    peak = float(np.argmax(smooth)) + 0.5
    near = np.abs((deg - peak + 45.0) % 90.0 - 45.0) <= window_deg
    if near.mean() < min_share:
        return None
    a = np.radians(4 * deg[near])
    return float(np.degrees(np.arctan2(np.sin(a).mean(), np.cos(a).mean()) / 4))


def _polarity(model: ObjectModel, center: np.ndarray, major: np.ndarray, brightness_gap: float,
              min_ratio: float = 1.5, end_share: float = 0.4) -> tuple[np.ndarray, bool]:
    """(major, polarity): which end of an elongated object's long axis is which, where they differ.

    By shape first: when both ends are the object's own and the outer ``end_share`` of its length
    at one end is ``min_ratio`` times as wide as at the other (a charger's base and its pins),
    ``major`` points to the wider end. Shading changes with the view; a width does not (on
    PlugCharger-v1 the brightness rule picked the pins' end from one side and the base's from the
    other). Else by brightness: toward the brighter half, when the halves differ by at least
    ``brightness_gap`` (a peg's coloured head; a cut-off view of it too)."""
    xy = model.points[:, :2]
    t = (xy - center) @ major
    v = (xy - center) @ np.array([-major[1], major[0]])
    if all(own_ends(model, t, reach=max(0.004, float(np.ptp(v)) / 2))):
        hi, lo = t >= (1 - end_share) * t.max(), t <= (1 - end_share) * t.min()
        if hi.any() and lo.any():
            w_hi, w_lo = float(np.ptp(v[hi])), float(np.ptp(v[lo]))
            if max(w_hi, w_lo) >= min_ratio * max(min(w_hi, w_lo), 1e-4):
                return (major if w_hi > w_lo else -major), True
    side = t > 0
    if not (side.any() and (~side).any()):
        return major, False
    lum = model.colors @ np.array([0.299, 0.587, 0.114])
    gap = float(lum[side].mean() - lum[~side].mean())
    return (major if gap >= 0 else -major), abs(gap) >= brightness_gap


def own_ends(model: ObjectModel, t: np.ndarray, reach: float = 0.004) -> tuple[bool, bool]:
    """Whether each end (low, high) of the points' coordinates ``t`` along an axis is the object's
    own: no outline point within ``reach`` of it is where the view stops (a finger over it, the
    image's border). Callers pass half the object's width: seen obliquely, a peg cut off by the
    image's border still showed an outline point 7 mm past the cut."""
    if model.complete or model.hidden_edge is None:
        return True, True
    hidden = model.hidden_edge
    return not bool(hidden[t <= t.min() + reach].any()), not bool(hidden[t >= t.max() - reach].any())
