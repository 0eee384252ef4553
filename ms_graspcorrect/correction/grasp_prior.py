"""A task's grasp prior: where, in the object's own frame, the task's grasps lie.

This is the offline stand-in for what a VLM reads from the instruction (the paper's grasp-guided
prompting): a peg is held behind its centre for an insertion, a cube at its centre for a stack.
The object's frame comes from perception only (:class:`ObjectFrame`, from an
:class:`~.stability.ObjectModel`): the sides of the minimum-area rectangle of the visible points
seen along the approach, their extents, the shape's symmetry (round, square: 90 deg, elongated: 180 deg) and,
where the two ends of the long axis differ in brightness (a peg's coloured head), its polarity.

A grasp is described by three features in that frame:

- ``yaw``: the closing axis' angle to the long axis, modulo the symmetry's period (and the
  jaws' own 180 deg);
- ``across``: the TCP's offset from the object's centre across the closing line (along the
  fingers' width), over the object's half-extent that way; signed toward the brighter end when
  the polarity is known, else its absolute value;
- ``along``: the absolute offset along the closing axis over the half-extent that way (the
  closing jaws centre the object along it, so the prior on it is loose).

:func:`fit_prior` fits each feature's median and a tolerance from demonstration grasps, in one of
two ways:

- from successful demonstrations only (``tolerance_from="spread"``): 3 robust standard deviations
  of their spread, at least a floor (:data:`FLOORS`): demonstrations that always grasp the same way
  say where the task grasps, not how far from there it still succeeds;
- from attempts labelled with their outcome, some failed (``tolerance_from="outcomes"``, e.g. a
  noisy policy's episodes): the median of the successful attempts (for an offset measured as an
  absolute value, the object's centre), and as the tolerance the ``OUTCOME_QUANTILE`` quantile of
  their deviations from it (at least :data:`MIN_TOLERANCE`), with no floor: how far from the
  task's grasp the task was still solved.

:meth:`GraspPrior.accepts` tells whether a grasp lies inside. Priors are small JSON files (``GraspPrior.save`` / ``load``); the package ships one per
task in ``ms_graspcorrect/correction/priors/`` (``ms-graspcorrect-fit-prior`` made them).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .stability import ObjectModel

PRIOR_DIR = Path(__file__).parent / "priors"
#: Tolerance floors: a demonstration set that always grasps the same way still admits these.
#: ``yaw``: with the Panda pads' 49 deg friction cone a grasp turned 30 deg still holds, and a
#: policy that re-aligns from the object's observed pose absorbs the turn (12 deg re-grasped
#: grasps that held; checked on development seeds, docs/results.md). ``along`` is loose: closing jaws push the object to their centre that way, so an offset along
#: the closing axis only matters once the object no longer fits between the open jaws.
FLOORS = dict(yaw=30.0, across=0.25, along=1.0)
#: Outcome-fitted tolerances: this quantile of the successful attempts' deviations, at least these.
OUTCOME_QUANTILE = 0.9
MIN_TOLERANCE = dict(yaw=5.0, across=0.05, along=0.1)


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

    @classmethod
    def from_model(cls, model: ObjectModel, brightness_gap: float = 8.0) -> ObjectFrame:
        import cv2

        xy = model.points[:, :2]
        # The minimum-area rectangle of the points seen along the approach: its sides are the
        # object's axes (principal axes are arbitrary for a square's points).
        (cx, cy), (w, h), ang = cv2.minAreaRect(xy.astype(np.float32))
        axes = _face_axes(model, ang)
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
        lum = model.colors @ np.array([0.299, 0.587, 0.114])
        side = ((xy - center) @ major) > 0
        polarity = False
        if period == 180.0 and side.any() and (~side).any():
            gap = float(lum[side].mean() - lum[~side].mean())
            polarity = abs(gap) >= brightness_gap
            if gap < 0:
                major = -major
        circle = rim is not None
        if circle:
            center, extents = rim[0], np.array([2 * rim[1], 2 * rim[1]])
        if handle is not None:  # a mug: its axis points to the handle, which tells its two ends apart
            major, polarity = handle, True
        return cls(center, major, extents, period, polarity, circle)

    def half_extent(self, direction: np.ndarray, model: ObjectModel) -> np.ndarray:
        """(K,) half the visible points' extent along each unit xy ``direction`` (K, 2) (a fitted
        rim's radius for a ``circle`` frame)."""
        if self.circle:
            return np.full(len(direction), self.extents[0] / 2)
        proj = (model.points[:, :2] - self.center) @ direction.T  # (N, K)
        return np.maximum((proj.max(0) - proj.min(0)) / 2, 1e-3)


def _rim_circle(model: ObjectModel, min_points: int = 20, band: float = 0.05, max_gap_deg: float = 25.0,
                min_arc_deg: float = 180.0) -> tuple[np.ndarray, float] | None:
    """(centre (2,), radius) of a round object's outer rim from its visible outline, or ``None``.

    A circle is fitted to the outline's points (algebraically), again to those not past 1.15 times
    their median distance from it (a mug's handle drops out), and again to those within ``band`` of
    the outer radius (the 85th percentile: a cup's inner rim drops out). The result is used only when
    those rim points run on continuously (no gap over ``max_gap_deg`` but the two largest: where
    the image's border or a finger cuts the rim) over at least ``min_arc_deg``; a box's outline
    meets such a circle only at its corners, and a handle or a straight side leaves it."""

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
    ang = np.sort(np.degrees(np.arctan2(xy[on, 1] - center[1], xy[on, 0] - center[0])))
    gaps = np.sort(np.diff(np.r_[ang, ang[0] + 360.0]))[::-1]
    if len(gaps) < 3 or gaps[2] > max_gap_deg or 360.0 - gaps[0] - gaps[1] < min_arc_deg:
        return None
    return center, radius


def _handle_direction(model: ObjectModel, center: np.ndarray, radius: float, beyond: float = 1.2,
                      min_points: int = 6, max_spread_deg: float = 30.0) -> np.ndarray | None:
    """(2,) unit xy direction from a round body's centre to its handle, or ``None``.

    A handle is a part of the outline that reaches past ``beyond`` times the rim's radius, on one
    side: at least ``min_points`` outline points there, within ``max_spread_deg`` (circular standard
    deviation) of their mean direction."""
    xy = model.points[model.edge, :2].astype(np.float64) - center
    d = np.linalg.norm(xy, axis=1)
    out = xy[d > beyond * radius] / d[d > beyond * radius, None]
    if len(out) < min_points:
        return None
    mean = out.mean(0)
    r = float(np.linalg.norm(mean))
    if r <= 0 or math.degrees(math.sqrt(max(-2 * math.log(min(r, 1.0)), 0.0))) > max_spread_deg:
        return None
    return mean / r


def _face_axes(model: ObjectModel, rect_deg: float, min_gain: float = 1.3, bin_m: float = 0.001) -> float | None:
    """The angle (deg, mod 90) of the outline's faces when they are not the minimum-area
    rectangle's sides (``rect_deg``), else ``None``.

    Seen in its own frame, a shape of faces at right angles has its outline's points on few lines
    of constant x or y. The turn (0.5 deg steps) at which the outline's coordinates pile up most
    on a ``bin_m`` grid is taken when they pile up ``min_gain`` times more than along the
    rectangle's sides: a cross, whose minimum-area rectangle is turned 45 deg from its arms. A
    box's faces are its rectangle's sides; a round outline piles up nowhere."""
    edge = model.points[model.edge, :2].astype(np.float64)
    if len(edge) < 12:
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


def grasp_features(frame: ObjectFrame, model: ObjectModel, poses: np.ndarray) -> dict[str, np.ndarray]:
    """(K,) yaw (deg), across and along for TCP ``poses`` (K, 4, 4) on the object."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    y = poses[:, :2, 1]
    y = y / np.maximum(np.linalg.norm(y, axis=1, keepdims=True), 1e-9)
    x = np.stack([-y[:, 1], y[:, 0]], -1)  # the fingers' width direction, horizontal
    d = poses[:, :2, 3] - frame.center
    across = (d * x).sum(1) / frame.half_extent(x, model)
    if frame.polarity:
        across = across * np.sign((x @ frame.major) + 1e-12)
    else:
        across = np.abs(across)
    along = np.abs((d * y).sum(1)) / frame.half_extent(y, model)
    ang = np.degrees(np.arctan2(y[:, 1], y[:, 0]) - math.atan2(frame.major[1], frame.major[0]))
    period = frame.period_deg or 180.0
    yaw = np.mod(ang, min(period, 180.0))
    return dict(yaw=yaw, across=across, along=along)


@dataclass
class GraspPrior:
    """Median and tolerance of each grasp feature for one task (see the module docstring).

    ``yaw`` is ``None`` when the demonstrations' objects were round (any turn will do) or the
    demonstrations disagree on it (their spread fills the period).
    """

    task: str
    yaw: tuple[float, float] | None  # (median deg, tolerance deg), modulo the period
    yaw_period: float
    across: tuple[float, float]
    along: tuple[float, float]
    signed: bool  # across is signed (the demonstrations' objects had a polarity)
    samples: int
    source: str = ""
    tolerance_from: str = "spread"  # or "outcomes" (see the module docstring)
    notes: dict = field(default_factory=dict)

    def accepts(self, features: dict[str, np.ndarray], frame: ObjectFrame, complete: bool = True,
                scale: float = 1.0) -> np.ndarray:
        """(K,) whether each grasp lies inside the prior (for an object of ``frame``'s shape), with
        the tolerances times ``scale`` (a correction aims well inside: ``scale < 1``).

        Where the view is not ``complete`` (the object runs out of the image or behind the
        hand) and the frame was not fitted to a round object's visible rim, the offsets are
        measured on a part of the object only and are not checked: only the yaw is."""
        ok = np.ones(len(features["yaw"]), bool)
        if complete or frame.circle:
            across = features["across"] if (self.signed and frame.polarity) else np.abs(features["across"])
            mean = self.across[0] if (frame.polarity or not self.signed) else abs(self.across[0])
            ok &= np.abs(across - mean) <= scale * self.across[1]
            ok &= np.abs(features["along"] - self.along[0]) <= scale * self.along[1]
        if self.yaw is not None and frame.period_deg is not None:
            period = min(frame.period_deg, self.yaw_period, 180.0)
            diff = np.abs(np.mod(features["yaw"] - self.yaw[0] + period / 2, period) - period / 2)
            ok &= diff <= scale * self.yaw[1]
        return ok

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(asdict(self), indent=1))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> GraspPrior:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
            for k in ("across", "along"):
                data[k] = tuple(data[k])
            if data.get("yaw") is not None:
                data["yaw"] = tuple(data["yaw"])
            return cls(**data)
        except FileNotFoundError:
            raise
        except (ValueError, TypeError, KeyError) as e:
            raise ValueError(f"{path} is not a grasp prior file ({type(e).__name__}: {e})") from e


def packaged_prior(task: str) -> GraspPrior | None:
    """The prior shipped for ``task``, or ``None``."""
    path = PRIOR_DIR / f"{task}.json"
    return GraspPrior.load(path) if path.is_file() else None


def resolve_prior(spec, task: str | None) -> GraspPrior | None:
    """``CorrectionConfig.grasp_prior``: ``None``, ``"auto"`` (the packaged one for the task, if
    any), a path, or a :class:`GraspPrior`."""
    if spec is None or isinstance(spec, GraspPrior):
        return spec
    if spec == "auto":
        return packaged_prior(task) if task else None
    path = Path(spec)
    if not path.is_file():
        raise FileNotFoundError(f"grasp prior file not found: {path} (fit one with ms-graspcorrect-fit-prior)")
    return GraspPrior.load(path)


def fit_prior(samples: list[tuple[ObjectModel, np.ndarray]], task: str, source: str = "",
              outcomes: list[bool] | None = None) -> GraspPrior:
    """Fit a prior from demonstration grasps: (object model from the pre-grasp view, TCP (4, 4)).

    With ``outcomes`` (one bool per sample) that include failures, the tolerances come from the
    outcomes (see the module docstring); otherwise from the successful samples' spread, at least
    :data:`FLOORS`."""
    if outcomes is not None:
        if len(outcomes) != len(samples):
            raise ValueError(f"{len(outcomes)} outcomes for {len(samples)} demonstration grasps")
        by_outcome = not all(outcomes)
        samples = [s for s, ok in zip(samples, outcomes) if ok]
    else:
        by_outcome = False
    if not samples:
        raise ValueError(f"no successful demonstration grasps to fit a prior for {task} from")
    feats, frames, complete = [], [], []
    for model, tcp in samples:
        frame = ObjectFrame.from_model(model)
        frames.append(frame)
        complete.append(model.complete or frame.circle)
        feats.append({k: float(v[0]) for k, v in grasp_features(frame, model, tcp[None]).items()})
    # The offsets only from views that saw the whole object (a cut-off view's centre is not the
    # object's); signed when most of those saw which end is which (then only from those).
    whole = [i for i, ok in enumerate(complete) if ok] or list(range(len(samples)))
    polar = [i for i in whole if frames[i].polarity]
    signed = len(polar) >= 0.6 * len(whole)
    use = polar if signed else whole
    across = np.array([feats[i]["across"] for i in use])
    across = across if signed else np.abs(across)
    along = np.array([feats[i]["along"] for i in whole])

    def tolerance(dev: np.ndarray, name: str) -> float:
        dev = np.abs(np.asarray(dev, dtype=np.float64))
        if by_outcome:
            return max(float(np.quantile(dev, OUTCOME_QUANTILE)), MIN_TOLERANCE[name])
        return max(3 * 1.4826 * float(np.median(dev)), FLOORS[name])

    periods = [f.period_deg for f in frames if f.period_deg is not None]
    yaw = None
    period = float(min(periods)) if periods else 180.0
    if len(periods) >= max(1, len(frames) // 2):
        period = min(period, 180.0)
        ang = np.array([f["yaw"] for f, fr in zip(feats, frames) if fr.period_deg is not None])
        # Circular median on the period: unwrap around the circular mean.
        mean = math.degrees(math.atan2(np.sin(np.radians(ang) * 360 / period).mean(),
                                       np.cos(np.radians(ang) * 360 / period).mean())) * period / 360
        dev = np.mod(ang - mean + period / 2, period) - period / 2
        med = float(np.mod(mean + np.median(dev) + period / 2, period) - period / 2)  # in [-period/2, period/2)
        tol = tolerance(np.mod(ang - med + period / 2, period) - period / 2, "yaw")
        yaw = None if tol >= period / 2 else (round(med, 2), round(tol, 2))

    def stat(v, name, unsigned: bool):
        # Outcome-fitted offsets that are absolute values are tolerances from the centre (0): the
        # median of a noisy policy's |offset| is not where the task grasps.
        med = 0.0 if (by_outcome and unsigned) else float(np.median(v))
        return round(med, 4), round(tolerance(v - med, name), 4)

    kinds = dict(Counter(str(f.period_deg) for f in frames))
    notes = dict(symmetry_counts=kinds, complete_views=len(whole) if any(complete) else 0, polar_views=len(polar))
    if by_outcome:
        notes.update(successes=len(samples), failures=len(outcomes) - len(samples), quantile=OUTCOME_QUANTILE,
                     min_tolerance=MIN_TOLERANCE)
    else:
        notes.update(floors=FLOORS)
    return GraspPrior(task=task, yaw=yaw, yaw_period=period, across=stat(across, "across", not signed),
                      along=stat(along, "along", True), signed=signed, samples=len(samples), source=source,
                      tolerance_from="outcomes" if by_outcome else "spread", notes=notes)
