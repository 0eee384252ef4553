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

:func:`fit_prior` fits each feature's median and a tolerance (3 robust standard deviations, at
least a floor) from demonstration grasps; :meth:`GraspPrior.accepts` tells whether a grasp lies
inside. Priors are small JSON files (``GraspPrior.save`` / ``load``); the package ships one per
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


@dataclass
class ObjectFrame:
    """The object's frame in the horizontal plane, from its visible points."""

    center: np.ndarray  # (2,) world xy: the centre of the extents along the axes
    major: np.ndarray  # (2,) unit; toward the brighter end when ``polarity`` is set
    extents: np.ndarray  # (2,) full extents along major and minor (m)
    period_deg: float | None  # yaw symmetry: None (round), 90 (square), 180 (elongated)
    polarity: bool

    @classmethod
    def from_model(cls, model: ObjectModel, brightness_gap: float = 8.0) -> ObjectFrame:
        import cv2

        xy = model.points[:, :2]
        # The minimum-area rectangle of the points seen along the approach: its sides are the
        # object's axes (principal axes are arbitrary for a square's points).
        (cx, cy), (w, h), ang = cv2.minAreaRect(xy.astype(np.float32))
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
        lum = model.colors @ np.array([0.299, 0.587, 0.114])
        side = ((xy - center) @ major) > 0
        polarity = False
        if period == 180.0 and side.any() and (~side).any():
            gap = float(lum[side].mean() - lum[~side].mean())
            polarity = abs(gap) >= brightness_gap
            if gap < 0:
                major = -major
        return cls(center, major, extents, period, polarity)

    def half_extent(self, direction: np.ndarray, model: ObjectModel) -> np.ndarray:
        """(K,) half the visible points' extent along each unit xy ``direction`` (K, 2)."""
        proj = (model.points[:, :2] - self.center) @ direction.T  # (N, K)
        return np.maximum((proj.max(0) - proj.min(0)) / 2, 1e-3)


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
    notes: dict = field(default_factory=dict)

    def accepts(self, features: dict[str, np.ndarray], frame: ObjectFrame, complete: bool = True,
                scale: float = 1.0) -> np.ndarray:
        """(K,) whether each grasp lies inside the prior (for an object of ``frame``'s shape), with
        the tolerances times ``scale`` (a correction aims well inside: ``scale < 1``).

        Where the view is not ``complete`` (the object runs out of the image or behind the
        hand), the offsets are measured on a part of the object only and are not checked: only
        the yaw is."""
        ok = np.ones(len(features["yaw"]), bool)
        if complete:
            across = features["across"] if (self.signed and frame.polarity) else np.abs(features["across"])
            mean = self.across[0] if (frame.polarity or not self.signed) else abs(self.across[0])
            ok &= np.abs(across - mean) <= scale * max(self.across[1], FLOORS["across"])
            ok &= np.abs(features["along"] - self.along[0]) <= scale * max(self.along[1], FLOORS["along"])
        if self.yaw is not None and frame.period_deg is not None:
            period = min(frame.period_deg, self.yaw_period, 180.0)
            diff = np.abs(np.mod(features["yaw"] - self.yaw[0] + period / 2, period) - period / 2)
            ok &= diff <= scale * max(self.yaw[1], FLOORS["yaw"])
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


def fit_prior(samples: list[tuple[ObjectModel, np.ndarray]], task: str, source: str = "") -> GraspPrior:
    """Fit a prior from demonstration grasps: (object model from the pre-grasp view, TCP (4, 4))."""
    if not samples:
        raise ValueError(f"no demonstration grasps to fit a prior for {task} from")
    feats, frames, complete = [], [], []
    for model, tcp in samples:
        frame = ObjectFrame.from_model(model)
        frames.append(frame)
        complete.append(model.complete)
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
        tol = max(3 * _robust_std(dev), FLOORS["yaw"])
        yaw = None if tol >= period / 2 else (round(med, 2), round(tol, 2))

    def stat(v, floor):
        return round(float(np.median(v)), 4), round(max(3 * _robust_std(v), floor), 4)

    kinds = dict(Counter(str(f.period_deg) for f in frames))
    return GraspPrior(task=task, yaw=yaw, yaw_period=period, across=stat(across, FLOORS["across"]),
                      along=stat(along, FLOORS["along"]), signed=signed, samples=len(samples), source=source,
                      notes=dict(symmetry_counts=kinds, floors=FLOORS, complete_views=len(whole) if any(complete) else 0,
                                 polar_views=len(polar)))


def _robust_std(v: np.ndarray) -> float:
    v = np.asarray(v, dtype=np.float64)
    return float(1.4826 * np.median(np.abs(v - np.median(v)))) if len(v) else 0.0
