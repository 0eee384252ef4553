"""How likely a task is to succeed from a grasp, given where the grasp lies on the object.

The stability model says whether a grasp holds; it cannot say whether the task succeeds from
there. A peg held 15 deg askew or near its middle holds, and then fails at the hole (issue 27:
8 of 18 failures of a policy on PegInsertionSide-v1 passed the gate as stable). The success model
learns that from labelled attempts: a policy's grasps with the episode's outcome, each grasp
described by the grasp prior's features in the object's frame (:func:`.grasp_prior.grasp_features`):
``yaw`` (deg), ``across`` (over the object's half-extent), ``from_dark`` and ``from_bright`` (m
from an end of the long axis, where only that end is seen).

The model is a logistic regression on each feature's deviation from the successful attempts'
median (a circular median for the yaw), over a fixed scale, with a linear and a squared term::

    d_f = (x_f - median_f) / scale_f
    P(success | grasp) = sigmoid(bias + sum_f slope_f * d_f - sum_f curve_f * d_f ** 2)

(the yaw, symmetric, contributes ``-curve * |d|`` instead: a grasp turned either way loses alike),
with every ``curve_f >= 0``: the odds peak at one place along each feature (``best``), which need
not be the successes' median. A peg's successes centre where the policies held it (0.58 of the
half-length behind its centre on ManiSkill's solutions), while the success rate keeps rising
toward its tail (0.66 at 0.45-0.55, 0.94 at 0.65-0.75 on the attempts this was fitted from):
the peak says where a correction should aim. It is kept within the range the successful attempts
cover (their 10th to 90th percentile), so the model never sends a grasp where no attempt went. A
feature the view cannot measure (NaN) adds nothing. A task where the grasp's place does not
matter (any stable grasp lifts a cube) fits terms near zero, and the gate then keeps every
stable grasp, as before. Fitted by maximum likelihood with a small ridge (``l2``) on the terms
(:func:`fit_success_model`, SciPy's L-BFGS-B with bounds).

:meth:`SuccessModel.probability` is what the gate reads (:mod:`.grasp_choice`): a stable grasp is
kept unless its predicted success lies more than a margin below the model's best (at the task's
grasp).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

#: The modelled features. Not ``along`` (the offset along the closing axis): the closing jaws centre
#: the object that way, and on PegInsertionSide-v1's attempts its fitted term pointed off the
#: peg's centre line (a chance correlation of 345 attempts), which a correction would have aimed at.
FEATURES = ("yaw", "across", "from_dark", "from_bright")
#: Features whose odds fall off alike on both sides and linearly (``-curve * |d|``): a grasp turned
#: either way (on labelled PegInsertionSide-v1 attempts this fitted better than a square).
SYMMETRIC = ("yaw",)
#: One unit of deviation per feature: 10 deg, a tenth of a half-extent, 1 cm.
SCALES = dict(yaw=10.0, across=0.1, from_dark=0.01, from_bright=0.01)
#: A feature enters the model only when this many attempts measured it.
MIN_MEASURED = 10
#: :meth:`SuccessModel.peak` stops short of the odds' peak by this much log-odds (about 0.05 in
#: probability near 0.8).
KNEE_LOGIT = 0.25
#: The range the peak may lie in: these percentiles of the successful attempts.
RANGE_PERCENTILES = (10, 90)


def inputs(features: dict, measurable) -> dict:
    """The model's inputs from :func:`.grasp_prior.grasp_features`: one measure of where the grasp
    lies along the object, the best the view allows. ``across`` and ``along`` where the offsets
    from the centre are measurable (a whole view, a fitted rim; ``measurable``: bool or (K,)),
    else ``from_bright``, else ``from_dark`` (a peg's tail seen, or only its head): the three
    measure one thing and would count it three times together."""
    k = len(np.atleast_1d(features["yaw"]))
    whole = np.broadcast_to(np.asarray(measurable, bool), (k,))
    nan = np.full(k, np.nan)
    bright = np.atleast_1d(np.asarray(features.get("from_bright", nan), dtype=np.float64))
    dark = np.atleast_1d(np.asarray(features.get("from_dark", nan), dtype=np.float64))
    return dict(yaw=np.atleast_1d(features["yaw"]),
                across=np.where(whole, features["across"], np.nan), along=np.where(whole, features["along"], np.nan),
                from_bright=np.where(whole, np.nan, bright),
                from_dark=np.where(whole | np.isfinite(bright), np.nan, dark))


def _sigmoid(z):
    return 1.0 / (1.0 + np.exp(-np.clip(z, -40, 40)))


@dataclass
class SuccessModel:
    """``P(success | grasp features)`` for one task (see the module docstring)."""

    bias: float
    centers: dict  # feature -> the successful attempts' median (where the deviations are measured from)
    slopes: dict  # feature -> log-odds per unit of deviation
    curves: dict  # feature -> log-odds lost per squared unit of deviation (>= 0)
    ranges: dict  # feature -> (lo, hi): the successes' RANGE_PERCENTILES, where the peak may lie
    scales: dict = field(default_factory=lambda: dict(SCALES))
    yaw_period: float = 180.0
    attempts: int = 0
    successes: int = 0
    #: The success rate of the attempts the fit saw and the mean predicted probability on them
    #: (they agree for a fitted logistic model), and how many attempts measured each feature.
    notes: dict = field(default_factory=dict)

    def _unit(self, f: str, x) -> np.ndarray:
        d = np.atleast_1d(np.asarray(x, dtype=np.float64)) - self.centers[f]
        if f == "yaw":
            d = np.mod(d + self.yaw_period / 2, self.yaw_period) - self.yaw_period / 2
        return d / self.scales[f]

    def _term(self, f: str, d: np.ndarray) -> np.ndarray:
        """Feature ``f``'s log-odds at deviation ``d`` (units of its scale)."""
        if f in SYMMETRIC:
            return -self.curves[f] * np.abs(d)
        return self.slopes[f] * d - self.curves[f] * d ** 2

    def logit(self, features: dict) -> np.ndarray:
        z = np.atleast_1d(np.asarray(self.bias, dtype=np.float64))
        for f in self.centers:
            z = z + self._term(f, np.nan_to_num(self._unit(f, features.get(f, np.nan)), nan=0.0))
        return z

    def probability(self, features: dict) -> np.ndarray:
        """(K,) predicted success of grasps with these ``features`` (each a (K,) array)."""
        return _sigmoid(self.logit(features))

    def peak(self, slack: float = KNEE_LOGIT) -> dict[str, float]:
        """Where a correction should aim along each feature: from the successes' median toward
        where the odds peak (within the successes' range), the nearest point whose log-odds are
        within ``slack`` of the peak's (a gain smaller than that is not worth moving for)."""
        out = {}
        for f, c in self.centers.items():
            lo, hi = sorted(self._unit(f, v)[0] for v in self.ranges[f])
            v, w = self.slopes[f], self.curves[f]
            top = 0.0 if f in SYMMETRIC else (float(np.clip(v / (2 * w), lo, hi)) if w > 1e-9 else (hi if v > 0 else lo))
            ds = np.linspace(0.0, top, 201)
            gain = self._term(f, ds)
            d = float(ds[np.argmax(gain >= gain[-1] - slack)])
            value = c + d * self.scales[f]
            out[f] = float(np.mod(value, self.yaw_period)) if f == "yaw" else float(value)
        return out

    @property
    def best(self) -> float:
        """The predicted success at the :meth:`peak` of every feature."""
        return float(self.probability({f: np.array([v]) for f, v in self.peak().items()})[0])

    def best_given(self, features: dict) -> np.ndarray:
        """(K,) the predicted success at the :meth:`peak` of the features these grasps' views
        measure (each a (K,) array, NaN where unmeasured): what a correction could reach there."""
        peak = self.peak()
        k = len(np.atleast_1d(next(iter(features.values()))))
        at = {}
        for f in self.centers:
            x = np.broadcast_to(np.atleast_1d(np.asarray(features.get(f, np.nan), dtype=np.float64)), (k,))
            at[f] = np.where(np.isfinite(x), peak[f], np.nan)
        return self.probability(at)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> SuccessModel:
        data = dict(data)
        data["ranges"] = {k: tuple(v) for k, v in data["ranges"].items()}
        return cls(**data)


def _circular_median(x: np.ndarray, period: float) -> float:
    ang = np.radians(x) * 360 / period
    mean = math.degrees(math.atan2(np.sin(ang).mean(), np.cos(ang).mean())) * period / 360
    dev = np.mod(x - mean + period / 2, period) - period / 2
    return float(np.mod(mean + np.median(dev), period))


def fit_success_model(features: list[dict], outcomes: list[bool], yaw_period: float = 180.0,
                      l2: float = 0.02, absolute: tuple[str, ...] = ()) -> SuccessModel:
    """Fit the model (see the module docstring) on attempts' ``features`` (one dict of floats per
    attempt, NaN where unmeasured) and their ``outcomes``. Needs successes and failures both.

    ``absolute``: features measured as absolute offsets from the object's centre (``across`` when
    the object has no polarity). Their deviations are measured from 0, not from the
    successes' median: a noisy policy's median offset is not where the task grasps, and where the
    odds are flat the peak is the centre."""
    from scipy.optimize import minimize

    y = np.asarray(outcomes, dtype=np.float64)
    if len(features) != len(y):
        raise ValueError(f"{len(y)} outcomes for {len(features)} attempts")
    if len(y) == 0 or y.min() == y.max():
        raise ValueError("a success model needs successful and failed attempts both")
    centers, ranges, measured = {}, {}, {}
    for f in FEATURES:
        x = np.array([a.get(f, np.nan) for a in features], dtype=np.float64)
        good = np.isfinite(x) & (y > 0)
        if np.isfinite(x).sum() < MIN_MEASURED or good.sum() < 3:
            continue
        centers[f] = 0.0 if f in absolute else \
            round(_circular_median(x[good], yaw_period) if f == "yaw" else float(np.median(x[good])), 4)
        measured[f] = int(np.isfinite(x).sum())
        ranges[f] = (x[good], None)
    names = list(centers)
    model = SuccessModel(0.0, centers, {f: 0.0 for f in names}, {f: 0.0 for f in names}, {}, yaw_period=yaw_period)
    for f in names:  # the successes' RANGE_PERCENTILES, measured as deviations (the yaw wraps)
        d = model._unit(f, ranges[f][0]) * model.scales[f]
        ranges[f] = tuple(round(float(centers[f] + q), 4) for q in np.percentile(d, RANGE_PERCENTILES))
    model.ranges = ranges
    d = np.stack([np.nan_to_num(model._unit(f, [a.get(f, np.nan) for a in features]), nan=0.0) for f in names], 1) \
        if names else np.zeros((len(y), 0))
    k = len(names)
    sym = np.array([f in SYMMETRIC for f in names], bool)
    lin = np.where(sym, 0.0, d)  # a symmetric feature has no linear term ...
    sq = np.where(sym, np.abs(d), d ** 2)  # ... and falls off with |d|

    def loss(theta):
        b, v, w = theta[0], theta[1:1 + k], theta[1 + k:]
        z = b + lin @ v - sq @ w
        p = _sigmoid(z)
        nll = -np.mean(y * np.log(p + 1e-12) + (1 - y) * np.log(1 - p + 1e-12))
        g = (p - y) / len(y)
        return nll + l2 * float(v @ v + w @ w), np.r_[g.sum(), lin.T @ g + 2 * l2 * v, -(sq.T @ g) + 2 * l2 * w]

    theta0 = np.r_[math.log((y.mean() + 1e-3) / (1 - y.mean() + 1e-3)), np.zeros(2 * k)]
    res = minimize(loss, theta0, jac=True, method="L-BFGS-B", bounds=[(None, None)] * (1 + k) + [(0.0, None)] * k)
    model.bias = round(float(res.x[0]), 4)
    model.slopes = {f: round(float(v), 4) for f, v in zip(names, res.x[1:1 + k])}
    model.curves = {f: round(float(w), 4) for f, w in zip(names, res.x[1 + k:])}
    model.attempts, model.successes = len(y), int(y.sum())
    p = model.probability({f: np.array([a.get(f, np.nan) for a in features], dtype=np.float64) for f in names})
    model.notes = dict(success_rate=round(float(y.mean()), 3), mean_predicted=round(float(p.mean()), 3), l2=l2,
                       measured=measured)
    return model

