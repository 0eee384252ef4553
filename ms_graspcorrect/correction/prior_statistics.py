"""Robust statistics a grasp prior is fitted with: angles' median on a period, the centre of
absolute offsets (a folded normal's location), and the sizes of objects seen at one size."""

from __future__ import annotations

import math

import numpy as np


def circular_median(ang: np.ndarray, period: float) -> float:
    """The median of angles ``ang`` (deg) modulo ``period``, in [-period/2, period/2): unwrapped
    around their circular mean."""
    mean = math.degrees(math.atan2(np.sin(np.radians(ang) * 360 / period).mean(),
                                   np.cos(np.radians(ang) * 360 / period).mean())) * period / 360
    dev = np.mod(ang - mean + period / 2, period) - period / 2
    return float(np.mod(mean + np.median(dev) + period / 2, period) - period / 2)


def folded_centre(v: np.ndarray, zero_below: float = 1.5) -> float:
    """Where absolute values ``v`` >= 0 come from: the location mu of a folded normal |N(mu, s)|
    by its moments (Leone, Nelson & Nottingham 1961), 0 where mu / s comes out under
    ``zero_below`` (the moments cannot tell such a fold from one at 0: on 30 samples drawn at 0
    they said up to 1.5 s). Their median is not it: grasps at an object's middle with 2 mm of
    scatter have a median |offset| of 1.3 mm, and a target aimed there lands 1.3 mm to one side.
    (E|X|)^2 / E[X^2] is 2/pi at mu = 0 and rises to 1; it is inverted by bisection."""
    v = np.abs(np.asarray(v, dtype=np.float64))
    m1, m2 = float(v.mean()), float((v ** 2).mean())
    if m2 <= 0:
        return 0.0
    ratio = m1 * m1 / m2
    from math import erf, exp, pi, sqrt

    def r(theta: float) -> float:  # (E|X|)^2 / E[X^2] for mu / s = theta
        e = sqrt(2 / pi) * exp(-theta * theta / 2) + theta * erf(theta / sqrt(2))
        return e * e / (1 + theta * theta)

    if ratio <= r(zero_below):
        return 0.0
    lo, hi = 0.0, 50.0
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if r(mid) < ratio else (lo, mid)
    theta = (lo + hi) / 2
    return float(theta * sqrt(m2 / (1 + theta * theta)))


def one_sizes(sizes: dict[str, list[float]], min_views: int = 3, spread: float = 0.05) -> dict[str, float]:
    """name -> median size (mm) of ``sizes`` (name -> sizes in m, one per view), for the objects
    seen ``min_views`` times at least at one size: the views' robust spread (1.4826 MAD) at most
    ``spread`` of their median (a task that draws a peg's length gives its pegs none)."""
    out = {}
    for name, v in sorted(sizes.items()):
        med = float(np.median(v))
        if len(v) >= min_views and 1.4826 * float(np.median(np.abs(np.subtract(v, med)))) <= spread * med:
            out[name] = round(1000 * med, 1)
    return out
