"""Which of a noisy view's pixels lie above the fingertips (:func:`layer_above`).

The stability model scores a grasp on the object's *layer*: its mask's pixels above the
fingertips (:meth:`.stability.ObjectModel.from_view`), and where there are none (the fingertips
above the object's top) on the whole mask. With a depth camera's noise (1.35 mm on the table at
the hand camera's 0.14 m, docs/sensing.md, and more further off) a face within a millimetre or
two of the fingertips is above them at some pixels and below at others, and per pixel the layer
becomes a scatter of specks or a random patch of the face:

- PegInsertionSide-v1 seed 4002: the peg's top 1.4 mm under the fingertips; 13 lifted pixels
  were the whole model, and every grasp had nothing between its jaws (the exact view's model is
  the whole mask, and its correction succeeds);
- seed 2007: the top 0.7 mm under them; dropping the specks alone left a 35-point patch of the
  face, with the same result.

So on a repaired view a pixel whose height is within ``band`` of the fingertips' (where the noise
can put it on either side) has its height read from the surface around it: the median depth of
the mask's pixels in a ``window`` x ``window`` window (which keeps to the larger side of an edge,
unlike a mean or a plane across it). A pixel clearly above or below keeps its own: a cup's rim
2-3 px wide, far above the fingertips, stays in the layer even where the window takes in more of
the cup's inside than of the rim. Of what is then above the fingertips only pieces of at least
``min_piece`` pixels are the layer.
"""

from __future__ import annotations

import warnings

import cv2
import numpy as np

from ms_graspcorrect.detection.geometry import ObjectView

#: How near (m) the fingertips' height a pixel's own height is too noisy to place it: about 2
#: sigma of the depth noise at the hand camera's range (1.35 mm at 0.14 m, docs/sensing.md) ...
LAYER_BAND = 0.003
#: ... the window (px) of the median its height is read from there ...
LAYER_WINDOW = 5
#: ... and the least piece (px, 8-connected) of the mask above the fingertips that is a layer.
LAYER_MIN_PIECE = 16


def surface_depth(depth: np.ndarray, mask: np.ndarray, ys: np.ndarray, xs: np.ndarray,
                  window: int = LAYER_WINDOW) -> np.ndarray:
    """(N,) at the pixels (``ys``, ``xs``: ``mask``'s, with depth): the median depth of ``mask``'s
    pixels with depth in the ``window`` x ``window`` window around each (of the middle two where
    they are even: across a step split evenly, halfway)."""
    r = window // 2
    d = np.pad(np.where(mask & (depth > 0), depth, np.nan).astype(np.float64), r, constant_values=np.nan)
    around = np.stack([d[ys + dy, xs + dx] for dy in range(window) for dx in range(window)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a pixel's own depth is always there
        return np.nanmedian(around, axis=0)


def layer_above(view: ObjectView, mask: np.ndarray, ys: np.ndarray, xs: np.ndarray, z: np.ndarray, layer_z: float,
                band: float = LAYER_BAND, window: int = LAYER_WINDOW, min_piece: int = LAYER_MIN_PIECE) -> np.ndarray:
    """(H, W) bool: the pixels (``ys``, ``xs``: ``mask``'s with depth, their heights ``z``) of a
    repaired ``view`` that lie above ``layer_z``, those within ``band`` of it by the surface around
    them, in pieces of at least ``min_piece`` pixels; may be empty."""
    near = np.abs(z - layer_z) <= band
    z = z.copy()
    if near.any():
        d = surface_depth(view.depth, mask, ys[near], xs[near], window)
        z[near] = view.backproject(np.stack([xs[near], ys[near]], -1).astype(np.float64), d)[:, 2]
    above = np.zeros(mask.shape, bool)
    above[ys, xs] = z >= layer_z
    _, piece, stats, _ = cv2.connectedComponentsWithStats(above.astype(np.uint8), connectivity=8)
    return np.isin(piece, 1 + np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= min_piece))
