"""A task's grasp prior: where, in the object's own frame, the task's grasps lie.

This is the offline stand-in for what a VLM reads from the instruction (the paper's grasp-guided
prompting): a peg is held behind its centre for an insertion, a cube at its centre for a stack.
The object's frame comes from perception only (:class:`~.object_frame.ObjectFrame`, from one view
or, where it cuts the object off, from earlier frames too: :mod:`.wide_view`).

A grasp is described by these features in that frame:

- ``yaw``: the closing axis' angle to the long axis, modulo the symmetry's period (and the
  jaws' own 180 deg);
- ``across``: the TCP's offset from the object's centre across the closing line (along the
  fingers' width), over the object's half-extent that way; signed toward the object's polar end
  (the brighter or the wider one) when the polarity is known, else its absolute value;
- ``along``: the absolute offset along the closing axis over the half-extent that way (the
  closing jaws centre the object along it, so the prior on it is loose);
- ``from_dark``, ``from_bright``: the distance (m) along the long axis from its dark (-major) and
  bright (+major) end, where the views see that end (NaN elsewhere). On a view that sees one end
  of a long object only, its centre is unknown and these are all the prior checks besides the yaw;
- ``side``: the bearing of the TCP from the object's centre in the robot base's frame. Only a
  correction's target reads it, and only where the demonstrations closed off the object's middle
  on one side of it (a square ring by the wall facing the robot): a policy that plans the rest of
  its task from the grasp it believes expects the object there, and a symmetric object's opposite
  wall, as stable and as near, holds it mirrored in the hand.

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

``ms-graspcorrect-fit-prior --outcomes`` does neither alone: it fits the spread prior on the
successes (its floors the bounds of last resort) and a **success model** on every attempt
(:func:`.labelled_attempts.fit_with_outcomes`), which the gate reads (:mod:`.grasp_choice`).

:meth:`GraspPrior.accepts` tells whether a grasp lies inside. Priors are small JSON files
(``GraspPrior.save`` / ``load``); the package ships one per task in
``ms_graspcorrect/correction/priors/`` (``ms-graspcorrect-fit-prior`` made them, docs/hook.md).
A prior also keeps the size of each object its demonstrations saw at one size (``sizes``): under
imperfect sensing, the policy's grasp is judged on a shrunken outline at it (:meth:`GraspPrior.sized`).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .object_frame import ObjectFrame
from .prior_statistics import circular_median, folded_centre, one_sizes
from .stability import ObjectModel
from .success_model import SuccessModel

PRIOR_DIR = Path(__file__).parent / "priors"
#: Tolerance floors: a demonstration set that always grasps the same way still admits these; with
#: a success model they are the bounds of last resort (a grasp outside is corrected whatever the
#: model predicts). ``end``: 1.5 cm either way from a long object's seen end (PegInsertionSide-v1's
#: reference grasp, half a half-length from the tail, lies 4.25-6.25 cm from it as the pegs vary).
#: ``yaw``: with the Panda pads' 49 deg friction cone a grasp turned 30 deg still holds, and a
#: policy that re-aligns from the object's observed pose absorbs the turn (12 deg re-grasped
#: grasps that held; checked on development seeds, docs/history/results_rounds_1-8.md). ``along`` is loose: closing jaws push the object to their centre that way, so an offset along
#: the closing axis only matters once the object no longer fits between the open jaws.
FLOORS = dict(yaw=30.0, across=0.25, along=1.0, end=0.015)
#: Outcome-fitted tolerances: this quantile of the successful attempts' deviations, at least these.
OUTCOME_QUANTILE = 0.9
MIN_TOLERANCE = dict(yaw=5.0, across=0.05, along=0.1, end=0.005)
#: A correction's target window around where the demonstrations' grasps closed is one standard
#: deviation of theirs (1.4826 MAD), at least this (:attr:`GraspPrior.closes`): the nearest grasp
#: inside their 3-sigma spread lay 3 mm from a ring wall's middle, where the hole clears by 1.8.
WINDOW_FLOOR = dict(yaw=3.0, across=0.03, along=0.03)
#: Grasps this far along the closing line from the object's middle (over its half extent) are
#: not centred by the closing jaws: their target keeps to the window (:meth:`GraspPrior.target_window`).
OFF_CENTRE = 0.25
#: The side's window (:attr:`GraspPrior.closes`): the demonstrations' widest bearing from their
#: median, plus this (deg); fitted only where it comes out under 90 (the opposite side excluded).
SIDE_MARGIN_DEG = 20.0
#: An object is listed in :attr:`GraspPrior.no_axes` from this many of its views without axes at least.
MIN_NO_AXES_VIEWS = 3
#: The ends' tolerance (m from the end seen) is fitted from this many samples at least.
MIN_END_SAMPLES = 5
#: A noisy outline at most this many times smaller than the object's known size is taken at that
#: size (:meth:`GraspPrior.sized`); one smaller still is not taken to be the object's.
MAX_SIZE_SCALE = 1.5


def bearing(offsets: np.ndarray, base_yaw: float = 0.0) -> np.ndarray:
    """(K,) the bearing (deg, in [-180, 180)) of xy ``offsets`` (K, 2) from an object's centre, in
    the frame of a robot base of world yaw ``base_yaw`` (rad): a grasp's ``side``."""
    return np.mod(np.degrees(np.arctan2(offsets[:, 1], offsets[:, 0]) - base_yaw) + 180.0, 360.0) - 180.0


def side_gap(a, b) -> np.ndarray:
    """How far apart (deg, 0-180) bearings ``a`` and ``b`` are."""
    return np.abs(np.mod(np.asarray(a) - b + 180.0, 360.0) - 180.0)


def grasp_features(frame: ObjectFrame, model: ObjectModel, poses: np.ndarray, base_yaw: float = 0.0) -> dict[str, np.ndarray]:
    """(K,) yaw (deg), across and along for TCP ``poses`` (K, 4, 4) on the object, the distances
    from its ends, and ``side``: the bearing (deg, in [-180, 180)) of the TCP from the object's
    centre in the robot base's frame (``base_yaw``: the base's world yaw, rad)."""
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
    from_dark, from_bright = frame.from_ends(poses[:, :2, 3])
    return dict(yaw=yaw, across=across, along=along, from_dark=from_dark, from_bright=from_bright,
                side=bearing(d, base_yaw))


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
    #: (median m, tolerance m) of the grasp's distance from the long axis' dark and bright end
    #: (``from_dark``, ``from_bright``), checked where the view sees that end but not the whole
    #: object; from views that saw the end.
    ends: dict = field(default_factory=dict)
    #: The success model fitted from labelled attempts (:mod:`.success_model`), or empty.
    success: dict = field(default_factory=dict)
    #: Where the demonstrations' grasps closed (yaw, across, along medians of the TCP once the
    #: jaws had closed, on the object as the pre-grasp view saw it): a correction's aim, where the
    #: hand at the grasp moment was still on its way (:func:`.demonstrations.trajectory_grasps`).
    #: Empty for priors fitted without it: the medians are the aim.
    closes: dict = field(default_factory=dict)
    #: Objects (by name) whose demonstrations' views mostly had no axes of their own
    #: (:attr:`.object_frame.ObjectFrame.axes_known`, a triangle's): their grasps' yaw is not
    #: judged, whatever a view of them says (a noisy triangle's outline can look square).
    no_axes: list = field(default_factory=list)
    #: Objects' sizes (by name, mm): the median over the demonstrations' whole views of
    #: :attr:`~.object_frame.ObjectFrame.size`, for objects seen at one size
    #: (:func:`~.prior_statistics.one_sizes`). Read only under imperfect sensing (:meth:`sized`).
    sizes: dict = field(default_factory=dict)

    def sized(self, frame: ObjectFrame, target: str | None) -> ObjectFrame:
        """``frame`` at the object's known size where a noisy mask left its outline smaller, so that
        a grasp's offsets are over the object's half extents (a segmenter's boundary error takes 2 mm
        off a 2 cm shape's side). Never smaller: an outline larger than the object has bled into a
        neighbour, and is not judged more strictly for it. As it is on a view that does not measure
        offsets, for an object of unknown size, or past :data:`MAX_SIZE_SCALE` (not its outline)."""
        known = self.sizes.get(target) if target is not None else None
        if not known or not frame.measurable or frame.size <= 0.0:
            return frame
        s = known / 1000.0 / frame.size
        return replace(frame, scale=round(s, 4)) if 1.0 < s <= MAX_SIZE_SCALE else frame

    def target_aim(self) -> dict:
        """Where a correction's target aims, per feature: the success model's peak, else where
        the demonstrations' grasps closed; features it leaves out aim at the medians."""
        success = self.success_model
        closes = {k: v for k, v in self.closes.items() if k != "window"}
        return {**closes, **(success.peak() if success is not None else {})}

    def target_window(self) -> dict:
        """The tolerance along the closing line a correction's target must also meet where the
        demonstrations' grasps closed off the object's middle that way (``along`` at least
        :data:`OFF_CENTRE`: a ring's wall, which the closing jaws centre, not the ring): the spread of
        where they closed. Empty otherwise (closing jaws centre the object; a tighter window there
        moved PlaceCups-v1's mug re-grasps 1.5-2.6 mm and lost 4 of 30), or with a success model."""
        window = self.closes.get("window", {})
        if self.success or "along" not in window or self.closes.get("along", 0.0) < OFF_CENTRE:
            return {}
        return {k: window[k] for k in ("along", "side") if k in window}

    def accepts(self, features: dict[str, np.ndarray], frame: ObjectFrame, complete: bool = True,
                scale: float = 1.0, aim: dict | None = None, window: dict | None = None) -> np.ndarray:
        """(K,) whether each grasp lies inside the prior (for an object of ``frame``'s shape), with
        the tolerances times ``scale`` (a correction aims well inside: ``scale < 1``), around the
        medians or, for the features ``aim`` names, around those values (a success model's peak),
        and at most ``window``'s tolerance for the features it names (where the demonstrations'
        grasps closed: :attr:`closes`).

        Where the view is not ``complete`` (the object runs out of the image or behind the
        hand) and the frame was not fitted to a round object's visible rim, the offsets are
        measured on a part of the object only and are not checked: only the yaw is."""
        aim, window = aim or {}, window or {}
        within = lambda name, t: min(scale * t, window.get(name, np.inf))  # noqa: E731  (a tolerance)
        ok = np.ones(len(features["yaw"]), bool)
        if complete or frame.measurable:
            across = features["across"] if (self.signed and frame.polarity) else np.abs(features["across"])
            mean = aim.get("across", self.across[0])
            mean = mean if (frame.polarity or not self.signed) else abs(mean)
            ok &= np.abs(across - mean) <= within("across", self.across[1])
            ok &= np.abs(features["along"] - aim.get("along", self.along[0])) <= within("along", self.along[1])
            if "side" in window and "side" in aim and "side" in features:  # the side the task's grasps close on
                ok &= side_gap(features["side"], aim["side"]) <= window["side"]
        else:  # one end of the long axis seen: the distance from it
            for end, (med, tol) in self.ends.items():
                v = np.asarray(features.get(f"from_{end}", np.nan), dtype=np.float64)
                ok &= ~(np.isfinite(v) & (np.abs(v - aim.get(f"from_{end}", med)) > scale * tol))
        if self.yaw is not None and frame.period_deg is not None and frame.axes_known:
            period = min(frame.period_deg, self.yaw_period, 180.0)
            diff = np.abs(np.mod(features["yaw"] - aim.get("yaw", self.yaw[0]) + period / 2, period) - period / 2)
            ok &= diff <= within("yaw", self.yaw[1])
        return ok

    @property
    def success_model(self) -> SuccessModel | None:
        """The :class:`~.success_model.SuccessModel` fitted with the prior, or ``None``."""
        return SuccessModel.from_dict(self.success) if self.success else None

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
            data["ends"] = {k: tuple(v) for k, v in data.get("ends", {}).items()}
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
    any), a JSON path, a folder holding ``<task>.json`` (``ms-graspcorrect-fit-prior --out``), or a
    :class:`GraspPrior`."""
    if spec is None or isinstance(spec, GraspPrior):
        return spec
    if spec == "auto":
        return packaged_prior(task) if task else None
    path = Path(spec)
    if path.is_dir():
        if not (path / f"{task}.json").is_file():
            raise FileNotFoundError(f"no grasp prior for {task} in {path} (fit one with ms-graspcorrect-fit-prior "
                                    f"--tasks {task} --out {path})")
        path = path / f"{task}.json"
    if not path.is_file():
        raise FileNotFoundError(f"grasp prior file not found: {path} (fit one with ms-graspcorrect-fit-prior)")
    return GraspPrior.load(path)


def fit_prior(samples: list[tuple[ObjectModel, np.ndarray]], task: str, source: str = "",
              outcomes: list[bool] | None = None, absolute_at_centre: bool = False) -> GraspPrior:
    """Fit a prior from demonstration grasps: (object model from the pre-grasp view, TCP (4, 4)[,
    the object's frame, the TCP where the jaws closed, the robot base's yaw (rad), the object's name]).

    With ``outcomes`` (one bool per sample) that include failures, the tolerances come from the
    outcomes (see the module docstring); otherwise from the successful samples' spread, at least
    :data:`FLOORS`. ``absolute_at_centre``: offsets measured as absolute values are centred on the
    object's centre (0), as for outcome-fitted tolerances (a noisy policy's successes: the median of
    their absolute offsets is not where the task grasps)."""
    if outcomes is not None:
        if len(outcomes) != len(samples):
            raise ValueError(f"{len(outcomes)} outcomes for {len(samples)} demonstration grasps")
        by_outcome = not all(outcomes)
        samples = [s for s, ok in zip(samples, outcomes) if ok]
    else:
        by_outcome = False
    if not samples:
        raise ValueError(f"no successful demonstration grasps to fit a prior for {task} from")
    feats, frames, complete, closed, names = [], [], [], [], []
    for model, tcp, *given in samples:
        frame = given[0] if given and given[0] is not None else ObjectFrame.from_model(model)
        frames.append(frame)
        complete.append(model.complete or frame.measurable)
        base_yaw = float(given[2]) if len(given) > 2 and given[2] is not None else 0.0
        names.append(given[3] if len(given) > 3 else None)
        feats.append({k: float(v[0]) for k, v in grasp_features(frame, model, tcp[None], base_yaw).items()})
        shut = given[1] if len(given) > 1 else None
        closed.append(None if shut is None else
                      {k: float(v[0]) for k, v in grasp_features(frame, model, np.asarray(shut)[None], base_yaw).items()})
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
    # Objects whose views mostly had no axes of their own (a triangle's), and the yaw from the
    # frames whose axes are the object's.
    unaxed = Counter(n for n, f in zip(names, frames) if n is not None and f.period_deg is not None and not f.axes_known)
    seen = Counter(n for n in names if n is not None)
    no_axes = sorted(n for n, k in unaxed.items() if k >= MIN_NO_AXES_VIEWS and k > seen[n] / 2)
    ang = np.array([f["yaw"] for f, fr, n in zip(feats, frames, names)
                    if fr.period_deg is not None and fr.axes_known and n not in no_axes])
    yaw = None
    period = float(min(periods)) if periods else 180.0
    if len(periods) >= max(1, len(frames) // 2) and len(ang) >= max(1, len(periods) // 2):
        period = min(period, 180.0)
        # Circular median on the period: unwrap around the circular mean.
        med = circular_median(ang, period)
        tol = tolerance(np.mod(ang - med + period / 2, period) - period / 2, "yaw")
        yaw = None if tol >= period / 2 else (round(med, 2), round(tol, 2))

    def stat(v, name, unsigned: bool):
        # Outcome-fitted offsets that are absolute values are tolerances from the centre (0): the
        # median of a noisy policy's |offset| is not where the task grasps.
        med = 0.0 if ((by_outcome or absolute_at_centre) and unsigned) else float(np.median(v))
        return round(med, 4), round(tolerance(v - med, name), 4)

    ends = {}
    for end in ("dark", "bright"):
        v = np.array([f[f"from_{end}"] for f in feats if np.isfinite(f[f"from_{end}"])])
        if len(v) >= MIN_END_SAMPLES:
            med = float(np.median(v))
            ends[end] = (round(med, 4), round(tolerance(v - med, "end"), 4))
    closes = {}
    shut = [i for i in whole if closed[i] is not None]
    if shut and len(shut) >= 0.6 * len(whole):
        spread = lambda dev, name: round(max(1.4826 * float(np.median(np.abs(dev))), WINDOW_FLOOR[name]), 4)  # noqa: E731
        v = np.array([closed[i]["along"] for i in shut])
        closes = dict(along=round(folded_centre(v), 4))
        window = dict(along=spread(v - closes["along"], "along"))
        v = np.array([closed[i]["across"] for i in shut if i in use])
        if len(v):
            v = v if signed else np.abs(v)
            closes["across"] = round(float(np.median(v)) if signed else folded_centre(v), 4)
            window["across"] = spread(v - closes["across"], "across")
        v = np.array([closed[i]["yaw"] for i in shut if frames[i].axes_known])
        if yaw is not None and len(v):
            closes["yaw"] = round(circular_median(v, period), 2)
            window["yaw"] = spread(np.mod(v - closes["yaw"] + period / 2, period) - period / 2, "yaw")
        if closes["along"] >= OFF_CENTRE:  # off the middle: on which side of the object
            v = np.array([closed[i]["side"] for i in shut])
            med = circular_median(v, 360.0)
            reach = float(side_gap(v, med).max()) + SIDE_MARGIN_DEG
            if reach < 90.0:
                closes["side"], window["side"] = round(med, 2), round(reach, 2)
        closes["window"] = window
    seen_at: dict[str, list[float]] = {}  # each object's size on the views that saw it whole
    for i in (i for i in whole if names[i] is not None and complete[i]):
        seen_at.setdefault(names[i], []).append(frames[i].size)
    kinds = dict(Counter(str(f.period_deg) for f in frames))
    notes = dict(symmetry_counts=kinds, complete_views=len(whole) if any(complete) else 0, polar_views=len(polar))
    if by_outcome:
        notes.update(successes=len(samples), failures=len(outcomes) - len(samples), quantile=OUTCOME_QUANTILE,
                     min_tolerance=MIN_TOLERANCE)
    else:
        notes.update(floors=FLOORS)
    return GraspPrior(task=task, yaw=yaw, yaw_period=period, across=stat(across, "across", not signed),
                      along=stat(along, "along", True), signed=signed, samples=len(samples), source=source,
                      tolerance_from="outcomes" if by_outcome else "spread", notes=notes, ends=ends, closes=closes,
                      no_axes=no_axes, sizes=one_sizes(seen_at))
