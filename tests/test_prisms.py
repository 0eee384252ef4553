"""The polygon geometry behind SortShape-v2's shapes and lid (no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ms_graspcorrect.tasks import prisms
from ms_graspcorrect.tasks.sort_shape_v2 import CLEARANCE, SHAPES, SortShapeV2Env


def _area(poly) -> float:
    return prisms.area_centroid(poly)[0]


def _edge_distance(p, a, b) -> float:
    """Distance of point p from the line through a and b."""
    d = b - a
    return abs(d[0] * (p[1] - a[1]) - d[1] * (p[0] - a[0])) / np.linalg.norm(d)


@pytest.mark.parametrize("name", list(SHAPES))
def test_lid_cell_is_the_cell_minus_the_hole_in_convex_pieces(name):
    shape = SHAPES[name]
    half = SortShapeV2Env.HOLE_PITCH / 2
    pieces = prisms.cell_minus_hole(half, shape.hole - shape.hole_center)
    bite = [p - shape.hole_center for p in shape.bite]
    assert all(prisms.is_convex(p) for p in pieces + bite)
    solid = sum(_area(p) for p in pieces + bite)
    hole = _area(shape.hole) - sum(_area(p) for p in shape.bite)
    assert solid == pytest.approx((2 * half) ** 2 - hole, rel=1e-9)
    # No piece pokes into the hole: sample points of the shape (in the cell's frame) lie in none.
    rng = np.random.default_rng(0)
    for piece in shape.pieces:
        piece = piece - shape.hole_center
        pts = rng.uniform(piece.min(0), piece.max(0), (4000, 2))
        pts = pts[_inside(piece, pts)]
        for lid in pieces + bite:
            assert not _inside(lid, pts).any(), name


def _inside(poly, pts) -> np.ndarray:
    ok = np.ones(len(pts), bool)
    for a, b in zip(poly, np.roll(poly, -1, 0)):
        ok &= (b[0] - a[0]) * (pts[:, 1] - a[1]) - (b[1] - a[1]) * (pts[:, 0] - a[0]) > 0
    return ok


def test_offset_star_clears_every_edge_by_the_clearance():
    star = prisms.star_polygon(0.013, 0.0065)
    hole = prisms.offset_polygon(star, CLEARANCE)
    for i in range(len(star)):
        a, b = star[i], star[(i + 1) % len(star)]
        ha, hb = hole[i], hole[(i + 1) % len(hole)]
        # The hole's edge is parallel to the shape's, CLEARANCE outward.
        assert _edge_distance(ha, a, b) == pytest.approx(CLEARANCE, abs=1e-12)
        assert _edge_distance(hb, a, b) == pytest.approx(CLEARANCE, abs=1e-12)
    assert _area(hole) > _area(star)


def test_rounded_corners_stay_inside_and_keep_the_faces():
    tri = prisms.regular_polygon(0.024 / math.sqrt(3), 3)
    rounded = prisms.round_corners(tri, 0.0015, segments=4)
    assert len(rounded) == 3 * 5 and prisms.is_convex(rounded)
    assert _area(rounded) < _area(tri)
    assert _inside(prisms.offset_polygon(tri, 1e-9), rounded).all()
    # The widest extent shrinks by r / sin(30 deg) - r at a 60 deg corner.
    assert rounded[:, 0].max() == pytest.approx(tri[:, 0].max() - (0.0015 / math.sin(math.pi / 6) - 0.0015), abs=1e-9)


def test_star_pieces_are_convex_and_tile_the_star():
    star = prisms.round_corners(prisms.star_polygon(0.013, 0.0065), 0.0015)
    pieces = prisms.star_pieces(star)
    assert len(pieces) == 5 and all(prisms.is_convex(p) for p in pieces)
    assert sum(_area(p) for p in pieces) == pytest.approx(_area(star), rel=1e-9)
    square = prisms.square(0.01)
    assert len(prisms.star_pieces(square)) == 1


def test_every_shape_is_convex_pieces_centred_on_its_centroid():
    for name, shape in SHAPES.items():
        assert all(prisms.is_convex(p) for p in shape.pieces), name
        np.testing.assert_allclose(prisms.union_centroid(shape.pieces), 0.0, atol=1e-9, err_msg=name)
    assert not prisms.is_convex(SHAPES["star"].hole) and SHAPES["moon"].bite  # the two non-convex holes


def test_mesh_files_are_written_once_by_content(tmp_path, monkeypatch):
    monkeypatch.setenv("MS_GRASPCORRECT_CACHE", str(tmp_path))
    text = prisms.prisms_obj([prisms.square(0.01)], -0.005, 0.005)
    a = prisms.mesh_file(text)
    b = prisms.mesh_file(text)
    assert a == b and a.startswith(str(tmp_path))
    lines = open(a).read().splitlines()
    assert sum(line.startswith("v ") for line in lines) == 4 + 4 + 4 * 4  # top, bottom, 4 sides
    assert sum(line.startswith("f ") for line in lines) == 2 + 2 + 4 * 2
    assert not list(tmp_path.rglob("*.tmp"))


def test_a_concave_collision_piece_is_refused():
    with pytest.raises(ValueError, match="must be convex"):
        prisms.add_prisms(None, [prisms.star_polygon(0.01, 0.004)], 0.0, 0.01, (1, 1, 1, 1))
