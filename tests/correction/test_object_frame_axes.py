"""Whether an object's frame has axes of its own (``ObjectFrame.axes_known``): a triangle's or a
five-pointed star's points spread alike every way, and the sides of their minimum-area rectangle
are one of several alike; the test takes the convex hull's symmetry (a star's is a pentagon's,
close enough to a square's that its axes count as known). SortShape-v2's expert grasps its triangular prism 43-50 deg from the
rectangle's side the frame took as its axis, outside the prior's 30 deg of its yaw: the hook
turned two such grasps that succeed alone 47 and 49 deg, and both failed (seeds 4005, 4008)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ms_graspcorrect.correction.grasp_choice import choose_grasp
from ms_graspcorrect.correction.grasp_prior import GraspPrior
from ms_graspcorrect.correction.object_frame import AXES_OVERLAP, ObjectFrame, rotation_overlap
from ms_graspcorrect.correction.stability import ObjectModel

from .synthetic_view import box_view, top_down_tcp


def _points(n_sides: int = 0, noise: float = 0.0, **box) -> np.ndarray:
    xy = ObjectModel.from_view(box_view(**box, corners=n_sides)).points[:, :2]
    return xy + np.random.default_rng(0).normal(0.0, noise, xy.shape)


@pytest.mark.parametrize("noise", [0.0, 0.0007])
def test_rotation_overlap_tells_a_square_from_a_triangle(noise):
    square = _points(noise=noise, length=0.03, width=0.03, height=0.02, yaw_deg=20.0)
    ring = _points(noise=noise, length=0.055, width=0.055, height=0.02, yaw_deg=20.0, hole=0.0286)
    triangle = _points(3, noise, length=0.03, width=0.03, height=0.02, yaw_deg=20.0)
    bar = _points(noise=noise, length=0.06, width=0.02, height=0.02)
    assert rotation_overlap(square, 90.0) > 0.9 and rotation_overlap(ring, 90.0) > 0.9
    assert rotation_overlap(triangle, 90.0) < 0.7 < AXES_OVERLAP
    assert rotation_overlap(bar, 180.0) > 0.9 and rotation_overlap(bar, 90.0) < 0.5


def test_a_triangles_frame_has_no_axes_and_its_yaw_is_not_judged():
    tri = ObjectModel.from_view(box_view(0.03, 0.03, 0.02, yaw_deg=20.0, corners=3))
    frame = ObjectFrame.from_model(tri)
    assert frame.period_deg is not None and not frame.axes_known
    for box in (dict(length=0.03, width=0.03), dict(length=0.055, width=0.055, hole=0.0286), dict(length=0.06, width=0.02)):
        assert ObjectFrame.from_model(ObjectModel.from_view(box_view(height=0.02, yaw_deg=20.0, **box))).axes_known, box
    # A square with a finger's strip over it (its points part in two) keeps its axes: the hull counts.
    square = ObjectModel.from_view(box_view(0.05, 0.05, 0.02, yaw_deg=20.0))
    keep = np.abs(square.points[:, 0] - 0.008) > 0.006
    assert rotation_overlap(square.points[keep, :2], 90.0) > 0.95
    # On a repaired view (imperfect sensing) the symmetry is not measured: the axes are taken as known.
    assert ObjectFrame.from_model(replace(tri, robust=True)).axes_known
    # A prior of yaw 0 +- 30 deg: a stable grasp 45 deg from the rectangle's side is kept on the
    # triangle, corrected on a square.
    prior = GraspPrior(task="t", yaw=(0.0, 30.0), yaw_period=90.0, across=(0.0, 1.0), along=(0.0, 1.0), signed=False,
                       samples=10)
    square = ObjectModel.from_view(box_view(0.03, 0.03, 0.02, yaw_deg=20.0))
    side = np.degrees(np.arctan2(*frame.major[::-1]))
    tcp = top_down_tcp(*frame.center, 0.012, side + 45.0)
    kept = choose_grasp(tri, tcp, half_span=0.03, prior=prior)
    assert kept.keep and kept.reason == "policy-grasp-stable" and kept.policy["object"]["axes_known"] is False
    turned = choose_grasp(square, top_down_tcp(0.0, 0.0, 0.012, 20.0 + 45.0), half_span=0.03, prior=prior)
    assert not turned.keep and "prior" in turned.reason


def test_a_prior_names_the_objects_without_axes_and_their_yaw_is_never_judged():
    """Fitted from demonstrations that name their objects (as SortShape-v2's do), the prior lists
    the triangle, whose views had no axes, and fits its yaw from the cubes alone. A grasp on an
    object of that name is not judged on its yaw even where its view looks square (a noisy
    triangle's outline can: realistic sensing on SortShape-v2 seed 4005)."""
    from ms_graspcorrect.correction.grasp_prior import fit_prior

    tri = ObjectModel.from_view(box_view(0.03, 0.03, 0.02, yaw_deg=20.0, corners=3))
    cube = ObjectModel.from_view(box_view(0.03, 0.03, 0.02, yaw_deg=20.0))
    side = np.degrees(np.arctan2(*ObjectFrame.from_model(tri).major[::-1]))
    samples = [(tri, top_down_tcp(*ObjectFrame.from_model(tri).center, 0.012, side + 45.0 + d), None, None, 0.0,
                "triangular_prism") for d in (-2.0, 0.0, 2.0, 4.0)]
    samples += [(cube, top_down_tcp(0.0, 0.0, 0.012, 20.0 + d), None, None, 0.0, "cube") for d in (-3.0, -1.0, 0.0, 1.0, 3.0, 5.0)]
    prior = fit_prior(samples, "t")
    assert prior.no_axes == ["triangular_prism"]
    assert prior.yaw is not None and abs(prior.yaw[0]) < 5.0  # the cubes' yaw, not pulled toward 45
    turned = top_down_tcp(0.0, 0.0, 0.012, 20.0 + 45.0)
    kept = choose_grasp(cube, turned, half_span=0.03, prior=prior, target="triangular_prism")
    assert kept.keep and kept.reason == "policy-grasp-stable" and kept.policy["object"]["axes_known"] is False
    assert not choose_grasp(cube, turned, half_span=0.03, prior=prior, target="cube").keep


def test_a_prior_from_triangles_alone_has_no_yaw():
    from ms_graspcorrect.correction.grasp_prior import fit_prior

    tri = ObjectModel.from_view(box_view(0.03, 0.03, 0.02, yaw_deg=20.0, corners=3))
    frame = ObjectFrame.from_model(tri)
    side = np.degrees(np.arctan2(*frame.major[::-1]))
    prior = fit_prior([(tri, top_down_tcp(*frame.center, 0.012, side + 45.0 + d)) for d in (-2.0, 0.0, 2.0, 4.0)], "t")
    assert prior.yaw is None and prior.no_axes == []  # unnamed objects: no list, and no yaw to judge
