"""Flat shapes extruded into prisms: polygons, their convex pieces, and plates with exact holes.

A star or a crescent is not convex, and PhysX collides convex shapes only, so a non-convex
footprint is given as convex polygons whose union is the footprint; each becomes one convex
collision prism. A plate with a hole is built the same way: for a hole whose outline is star-shaped
about its centre (every polygon here but a crescent), the ray from the centre through each vertex
cuts the plate's square cell into wedges, and the part of a wedge outside its hole edge is convex
(the intersection of the wedge, the cell and the half-plane beyond that edge). The union of those
pieces is exactly the cell minus the hole, so the hole is the polygon itself, not a rasterised
approximation. A crescent's hole is its outer disc's hole plus the bite (a lens, convex) put back.

SAPIEN builds convex collision shapes and meshes from files only, so each prism is written once as
a small OBJ file under a cache folder (``$MS_GRASPCORRECT_CACHE``, by default
``~/.cache/ms-graspcorrect/meshes``), named by a hash of its contents: nothing is downloaded.
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import sapien

from .builders import material

Polygon = np.ndarray  # (n, 2), counter-clockwise


def regular_polygon(radius: float, n: int, phase: float = 0.0, circumscribed: bool = False) -> Polygon:
    """``n`` vertices on a circle of ``radius`` (``circumscribed``: the edges touch that circle
    instead, so the polygon contains the disc)."""
    r = radius / math.cos(math.pi / n) if circumscribed else radius
    a = phase + 2 * math.pi * np.arange(n) / n
    return np.stack([r * np.cos(a), r * np.sin(a)], -1)


def star_polygon(outer: float, inner: float, points: int = 5) -> Polygon:
    """A star with ``points`` tips at ``outer`` (the first on +x) and notches at ``inner``."""
    a = math.pi * np.arange(2 * points) / points
    r = np.where(np.arange(2 * points) % 2 == 0, outer, inner)
    return np.stack([r * np.cos(a), r * np.sin(a)], -1)


def round_corners(poly: Polygon, radius: float, segments: int = 4) -> Polygon:
    """Each convex corner of ``poly`` replaced by an arc of ``radius`` (``segments`` edges), as a
    toy's moulded corners are: a jaw closing on a corner meets a rounded face, not a knife edge
    (PhysX let a 60 deg edge sink 6 mm into a finger pad and the shape turned in the hand)."""
    out = []
    n = len(poly)
    for i in range(n):
        prev, v, nxt = poly[i - 1], poly[i], poly[(i + 1) % n]
        a, b = prev - v, nxt - v
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        if a[0] * b[1] - a[1] * b[0] < 0:  # convex (ccw): round it
            half = math.acos(float(np.clip(a @ b, -1.0, 1.0))) / 2
            centre = v + (a + b) / np.linalg.norm(a + b) * radius / math.sin(half)
            start, end = v + a * radius / math.tan(half), v + b * radius / math.tan(half)
            t0 = math.atan2(*(start - centre)[::-1])
            t1 = math.atan2(*(end - centre)[::-1])
            t1 += 2 * math.pi * (t1 < t0)
            t = np.linspace(t0, t1, segments + 1)
            out.extend(np.stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)], -1))
        else:
            out.append(v)
    return np.array(out)


def star_pieces(poly: Polygon) -> list[Polygon]:
    """Convex pieces of a polygon star-shaped about the origin: the origin with each run of
    vertices between two concave ones (a star's points as kites); a convex polygon is one piece."""
    d_in, d_out = poly - np.roll(poly, 1, 0), np.roll(poly, -1, 0) - poly
    concave = np.flatnonzero(d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0] < 0)
    if len(concave) == 0:
        return [poly]
    n = len(poly)
    pieces = []
    for a, b in zip(concave, np.roll(concave, -1)):
        idx = np.arange(a, b + (n if b <= a else 0) + 1) % n
        pieces.append(np.vstack([np.zeros((1, 2)), poly[idx]]))
    return pieces


def area_centroid(poly: Polygon) -> tuple[float, np.ndarray]:
    x, y = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    c = np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6 * area)
    return float(area), c


def union_centroid(pieces: Sequence[Polygon]) -> np.ndarray:
    """Area centroid of non-overlapping polygons."""
    ac = [area_centroid(p) for p in pieces]
    total = sum(a for a, _ in ac)
    return sum(a * c for a, c in ac) / total


def is_convex(poly: Polygon, tol: float = 1e-12) -> bool:
    d = np.roll(poly, -1, 0) - poly
    cross = d[:, 0] * np.roll(d, -1, 0)[:, 1] - d[:, 1] * np.roll(d, -1, 0)[:, 0]
    return bool(np.all(cross >= -tol))


def offset_polygon(poly: Polygon, distance: float) -> Polygon:
    """Every edge moved ``distance`` outward along its normal (mitred corners): a hole that clears
    the polygon by exactly ``distance`` across each edge."""
    d = np.roll(poly, -1, 0) - poly
    normal = np.stack([d[:, 1], -d[:, 0]], -1) / np.linalg.norm(d, axis=1, keepdims=True)  # outward (ccw)
    n_in, n_out = np.roll(normal, 1, 0), normal  # the edges before and after each vertex
    bisector = (n_in + n_out) / (1 + (n_in * n_out).sum(-1, keepdims=True))
    return poly + distance * bisector


def clip(poly: Polygon, a: np.ndarray, b: np.ndarray) -> Polygon:
    """The part of convex ``poly`` left of the directed line a -> b (Sutherland-Hodgman)."""
    side = lambda p: (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])  # noqa: E731
    out = []
    for p, q in zip(poly, np.roll(poly, -1, 0)):
        sp, sq = side(p), side(q)
        if sp >= 0:
            out.append(p)
        if sp * sq < 0:
            out.append(p + (q - p) * sp / (sp - sq))
    return np.array(out).reshape(-1, 2)


def square(half: float, center=(0.0, 0.0)) -> Polygon:
    cx, cy = center
    return np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half], [cx - half, cy + half]])


def cell_minus_hole(half: float, hole: Polygon, min_area: float = 1e-9) -> list[Polygon]:
    """Convex pieces covering the square cell ``|x|, |y| <= half`` minus ``hole``, a polygon
    star-shaped about the origin (see the module's docstring)."""
    origin = np.zeros(2)
    pieces = []
    for v, w in zip(hole, np.roll(hole, -1, 0)):
        piece = clip(clip(clip(square(half), origin, v), w, origin), w, v)  # wedge v..w, beyond edge v -> w
        if len(piece) >= 3 and area_centroid(piece)[0] > min_area:
            pieces.append(piece)
    return pieces


def convex_intersection(a: Polygon, b: Polygon) -> Polygon:
    for p, q in zip(b, np.roll(b, -1, 0)):
        a = clip(a, p, q)
    return a


# ----------------------------------------------------------------------------- meshes
def _cache_dir() -> Path:
    root = os.environ.get("MS_GRASPCORRECT_CACHE")
    path = Path(root) if root else Path.home() / ".cache" / "ms-graspcorrect"
    path = path / "meshes"
    path.mkdir(parents=True, exist_ok=True)
    return path


def prisms_obj(pieces: Sequence[Polygon], z0: float, z1: float) -> str:
    """OBJ text of the prisms (each face its own vertices, so shading stays flat)."""
    vs, fs = [], []

    def face(points):
        base = len(vs) + 1
        vs.extend(points)
        fs.extend((base, base + i, base + i + 1) for i in range(1, len(points) - 1))

    for poly in pieces:
        lo = [(x, y, z0) for x, y in poly]
        hi = [(x, y, z1) for x, y in poly]
        face(hi)
        face(lo[::-1])
        for i in range(len(poly)):
            j = (i + 1) % len(poly)
            face([lo[i], lo[j], hi[j], hi[i]])
    lines = [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in vs] + [f"f {a} {b} {c}" for a, b, c in fs]
    return "\n".join(lines) + "\n"


def mesh_file(text: str) -> str:
    """Write ``text`` once under the cache folder (atomically: parallel builds are safe); its path."""
    path = _cache_dir() / f"{hashlib.sha1(text.encode()).hexdigest()[:16]}.obj"
    if not path.exists():
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".obj.tmp")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    return str(path)


def add_prisms(builder, pieces: Sequence[Polygon], z0: float, z1: float, color, density: float = 1000.0):
    """Each convex polygon of ``pieces`` as a collision prism between heights ``z0`` and ``z1`` of
    the actor's frame, and all of them as one visual mesh."""
    half = (z1 - z0) / 2
    for poly in pieces:
        if not is_convex(poly):
            raise ValueError(f"a collision piece must be convex (counter-clockwise): {poly.tolist()}")
        # Each hull around its own centroid, placed by the shape's pose: hulls cooked far from their
        # origin collided with pieces 2 cm away (PhysX reported -3 cm separations and threw a
        # crescent out of its hole).
        c = area_centroid(poly)[1]
        pose = sapien.Pose(p=[float(c[0]), float(c[1]), (z0 + z1) / 2])
        builder.add_convex_collision_from_file(mesh_file(prisms_obj([poly - c], -half, half)), pose=pose, density=density)
    builder.add_visual_from_file(mesh_file(prisms_obj(pieces, z0, z1)), pose=sapien.Pose(), material=material(color))
