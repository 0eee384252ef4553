"""The layer above the fingertips on a noisy view (:mod:`ms_graspcorrect.correction.noisy_layer`),
on a synthetic cup: a square wall 3 mm thick seen from above, its inside 3 cm lower, all in the mask."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ms_graspcorrect.correction.noisy_layer import layer_above, surface_depth
from ms_graspcorrect.correction.stability import ObjectModel
from tests.correction.synthetic_view import box_view


def cup_view():
    wall = box_view(length=0.06, width=0.06, height=0.05, hole=0.054)  # the wall's top at z = 0.05, 3 mm thick (2 px)
    full = box_view(length=0.06, width=0.06, height=0.05)
    inside = full.mask & ~wall.mask
    depth = np.where(inside, wall.depth + 0.03, wall.depth).astype(np.float32)  # the inside 3 cm lower
    return replace(wall, depth=depth, mask=full.mask), inside


def test_the_surface_depth_is_mostly_a_pixels_own_surface_but_not_on_a_thin_wall():
    """The median keeps a pixel to its own surface where that is the larger side of its window
    (the inside, the wall's corners), and reads a 2 px wall beside a lower inside from the inside."""
    view, inside = cup_view()
    ys, xs = np.nonzero(view.mask)
    d = surface_depth(view.depth, view.mask, ys, xs)
    on_wall = ~inside[ys, xs]
    far = np.abs(d - view.depth[ys, xs]) > 0.01  # read from the other side of the step
    assert far.mean() < 0.2  # most pixels keep their own surface's depth ...
    assert far[on_wall].mean() > 0.2  # ... but a thin wall's are often read from the inside


def test_a_thin_wall_far_above_the_fingertips_stays_in_the_layer():
    """The fingertips 1 cm under the wall's top, far outside the 3 mm band: the wall is the layer,
    on an exact view and on a repaired one alike, each pixel placed by its own height. Were every
    pixel read from the surface around it (``band`` 1 m), the wall's pixels beside the inside
    would drop out."""
    view, inside = cup_view()
    layer_z = 0.04
    exact = ObjectModel.from_view(view, layer_z=layer_z)
    repaired = ObjectModel.from_view(replace(view, repaired=True), layer_z=layer_z)
    assert len(repaired.points) == len(exact.points) and repaired.edge.sum() == exact.edge.sum()
    ys, xs = np.nonzero(view.mask)
    z = view.backproject(np.stack([xs, ys], -1).astype(np.float64), view.depth[ys, xs])[:, 2]
    wall = view.mask & ~inside
    assert (layer_above(view, view.mask, ys, xs, z, layer_z) == wall).all()
    everywhere = layer_above(view, view.mask, ys, xs, z, layer_z, band=1.0)
    assert everywhere.sum() < 0.9 * wall.sum()
