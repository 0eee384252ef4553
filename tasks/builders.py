"""Procedural objects built from SAPIEN primitives only (boxes and cylinders).

Nothing here loads a mesh file: these machines cannot download assets, and primitive collision
shapes are exact and cheap in PhysX. Hollow things (rings, cups, plates with holes) are unions of
boxes; a plate with arbitrary holes is rasterised on a grid and its solid cells merged into as
few boxes as the grid allows.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import sapien

# Rotates SAPIEN's cylinder axis (x) onto world z.
Z_UP_CYLINDER = sapien.Pose(q=[math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0])


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in an actor's frame: centre (x, y, z) and half sizes."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]


def material(color: Sequence[float]) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=list(color), roughness=0.6)


def add_boxes(builder, boxes: Sequence[Box], color, density: float = 1000.0, collision: bool = True):
    for b in boxes:
        pose = sapien.Pose(p=list(b.center))
        if collision:
            builder.add_box_collision(pose=pose, half_size=list(b.half), density=density)
        builder.add_box_visual(pose=pose, half_size=list(b.half), material=material(color))


def add_posed_boxes(builder, posed: Sequence[tuple[sapien.Pose, tuple]], color, density: float = 1000.0):
    """(pose, half size) boxes, turned as their poses say (a tube's or a cone's wall segments)."""
    for pose, half in posed:
        builder.add_box_collision(pose=pose, half_size=list(half), density=density)
        builder.add_box_visual(pose=pose, half_size=list(half), material=material(color))


def add_upright_cylinder(builder, radius, half_height, z, color, density=1000.0, collision=True):
    pose = sapien.Pose(p=[0.0, 0.0, z]) * Z_UP_CYLINDER
    if collision:
        builder.add_cylinder_collision(pose=pose, radius=radius, half_length=half_height, density=density)
    builder.add_cylinder_visual(pose=pose, radius=radius, half_length=half_height, material=material(color))


def square_ring_boxes(outer_half: float, inner_half: float, half_height: float) -> list[Box]:
    """Four walls of a square frame centred at the origin, hole of side ``2 * inner_half``."""
    w = (outer_half - inner_half) / 2
    c = inner_half + w
    return [
        Box((c, 0.0, 0.0), (w, outer_half, half_height)),
        Box((-c, 0.0, 0.0), (w, outer_half, half_height)),
        Box((0.0, c, 0.0), (inner_half, w, half_height)),
        Box((0.0, -c, 0.0), (inner_half, w, half_height)),
    ]


def tube_wall_boxes(outer_radius: float, wall: float, z0: float, z1: float, segments: int = 20) -> list[tuple[sapien.Pose, tuple]]:
    """Box segments approximating a vertical tube wall between heights ``z0`` and ``z1``.

    Returns (pose, half_size) pairs; each segment's tangential half width is chosen so that
    neighbouring segments overlap at the inner surface, leaving no gap.
    """
    r_mid = outer_radius - wall / 2
    half_t = outer_radius * math.tan(math.pi / segments)
    out = []
    for k in range(segments):
        a = 2 * math.pi * k / segments
        q = [math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]
        pose = sapien.Pose(p=[r_mid * math.cos(a), r_mid * math.sin(a), (z0 + z1) / 2], q=q)
        out.append((pose, (wall / 2, half_t, (z1 - z0) / 2)))
    return out


def mug_handle_boxes(outer_radius: float, z_low: float, z_high: float, opening: float, t: float = 0.004) -> list[Box]:
    """A closed handle loop on a cup's +x side: an outer bar and two arms back to the wall.

    The opening, in the cup's xz plane, spans ``outer_radius .. outer_radius + opening`` across
    and ``z_low + t .. z_high - t`` up; the bars are ``2 t`` thick.
    """
    arm = (opening + t) / 2
    return [
        Box((outer_radius + opening + t, 0.0, (z_low + z_high) / 2), (t, t, (z_high - z_low) / 2)),
        Box((outer_radius + arm, 0.0, z_high), (arm, t, t)),
        Box((outer_radius + arm, 0.0, z_low), (arm, t, t)),
    ]


def build_cup(scene, name: str, outer_radius: float, height: float, color, wall: float = 0.004,
              bottom: float = 0.006, handle: bool | Sequence[Box] = False, body_type: str = "dynamic",
              density: float = 600.0, scene_idxs=None):
    """An open cup standing on its base at z=0 of its frame (optionally a mug with a handle).

    ``handle=True`` gives a small loop over the upper 40% of the cup (an obstacle for the gripper:
    its 8 mm opening takes nothing); a list of boxes (:func:`mug_handle_boxes`) gives that handle.
    """
    builder = scene.create_actor_builder()
    add_upright_cylinder(builder, outer_radius, bottom / 2, bottom / 2, color, density)
    add_posed_boxes(builder, tube_wall_boxes(outer_radius, wall, bottom, height), color, density)
    if handle is True:
        handle = mug_handle_boxes(outer_radius, height * 0.5, height * 0.9, opening=0.008)
    if handle:
        add_boxes(builder, handle, color, density)
    builder.initial_pose = sapien.Pose(p=[0, 0, 2.0])
    if scene_idxs is not None:
        builder.set_scene_idxs(scene_idxs)
    return _build(builder, name, body_type)


def yaw_pitch_quat(yaw: float, pitch: float) -> list[float]:
    """wxyz quaternion of a turn by ``pitch`` about the local y axis after ``yaw`` about z (a box's
    or a cylinder's x axis ends ``pitch`` below the horizontal at ``yaw``; negative: above)."""
    cz, sz, cy, sy = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    return [cz * cy, -sz * sy, cz * sy, sz * cy]


def tapered_cup_wall(bottom_radius: float, top_radius: float, wall: float, z0: float, z1: float,
                     segments: int = 16) -> list[tuple[sapien.Pose, tuple]]:
    """Tilted box segments of a conical cup wall whose outer surface widens from ``bottom_radius``
    at ``z0`` to ``top_radius`` at ``z1`` (identical cups nest: one sits inside another, held by
    its base on the lower one's wall). Returns (pose, half_size) pairs; the segments overlap at
    the top's inner surface, so no gap opens anywhere."""
    tilt = math.atan2(top_radius - bottom_radius, z1 - z0)
    half_len = math.hypot(top_radius - bottom_radius, z1 - z0) / 2
    r_mid = (bottom_radius + top_radius) / 2 - wall / (2 * math.cos(tilt))
    half_t = top_radius * math.tan(math.pi / segments)
    out = []
    for k in range(segments):
        a = 2 * math.pi * k / segments
        q = yaw_pitch_quat(a, tilt)  # the segment's top outward
        out.append((sapien.Pose(p=[r_mid * math.cos(a), r_mid * math.sin(a), (z0 + z1) / 2], q=q),
                    (wall / 2, half_t, half_len)))
    return out


def build_tapered_cup(scene, name: str, bottom_radius: float, top_radius: float, height: float, color,
                      wall: float = 0.004, bottom: float = 0.005, density: float = 500.0):
    """A conical cup standing on its base at z=0 of its frame (:func:`tapered_cup_wall`)."""
    builder = scene.create_actor_builder()
    add_upright_cylinder(builder, bottom_radius, bottom / 2, bottom / 2, color, density)
    add_posed_boxes(builder, tapered_cup_wall(bottom_radius, top_radius, wall, bottom, height), color, density)
    builder.initial_pose = sapien.Pose(p=[0, 0, 2.0])
    return _build(builder, name, "dynamic")


def build_from_boxes(scene, name: str, boxes: Sequence[Box], color, body_type: str = "kinematic",
                     density: float = 1000.0, park_at=(0.0, 2.0, 0.0)):
    """One actor made of ``boxes`` (a fixture by default: kinematic, so it can be moved per episode).

    ``park_at`` is where it waits until the first episode places it.
    """
    builder = scene.create_actor_builder()
    add_boxes(builder, boxes, color, density)
    builder.initial_pose = sapien.Pose(p=list(park_at))
    return _build(builder, name, body_type)


def _build(builder, name: str, body_type: str):
    if body_type == "dynamic":
        return builder.build(name=name)
    if body_type == "kinematic":
        return builder.build_kinematic(name=name)
    if body_type == "static":
        return builder.build_static(name=name)
    raise ValueError(f"body_type must be one of dynamic, kinematic, static; got {body_type!r}")


def holed_plate_boxes(
    size_x: float,
    size_y: float,
    thickness: float,
    holes: Sequence[Callable[[np.ndarray, np.ndarray], np.ndarray]],
    cell: float = 0.0025,
    z: float = 0.0,
) -> list[Box]:
    """Solid boxes of a rectangular plate centred at the origin with holes cut out.

    Args:
        size_x, size_y: plate extent in metres.
        thickness: plate thickness; the plate spans ``z - thickness/2 .. z + thickness/2``.
        holes: functions ``inside(x, y) -> bool array`` over cell centres; a cell is removed
            when any function says it is inside a hole.
        cell: grid resolution. Hole outlines are exact to within half a cell.
    """
    nx, ny = int(round(size_x / cell)), int(round(size_y / cell))
    xs = (np.arange(nx) + 0.5) * cell - size_x / 2
    ys = (np.arange(ny) + 0.5) * cell - size_y / 2
    gx, gy = np.meshgrid(xs, ys, indexing="ij")  # (nx, ny)
    hole = np.zeros_like(gx, dtype=bool)
    for inside in holes:
        hole |= inside(gx, gy)
    solid = ~hole
    # Runs of solid cells along y for each x column, then merge equal runs of adjacent columns.
    runs: dict[tuple[int, int], int] = {}  # (y0, y1) -> x start of the open rectangle
    boxes: list[Box] = []

    def close(y0, y1, x0, x1):
        cx = (x0 + x1) / 2 * cell - size_x / 2
        cy = (y0 + y1) / 2 * cell - size_y / 2
        boxes.append(Box((cx, cy, z), ((x1 - x0) * cell / 2, (y1 - y0) * cell / 2, thickness / 2)))

    for i in range(nx + 1):
        col_runs = set()
        if i < nx:
            j = 0
            while j < ny:
                if solid[i, j]:
                    k = j
                    while k < ny and solid[i, k]:
                        k += 1
                    col_runs.add((j, k))
                    j = k
                else:
                    j += 1
        for key in list(runs):
            if key not in col_runs:
                close(key[0], key[1], runs.pop(key), i)
        for key in col_runs:
            runs.setdefault(key, i)
    return boxes


def rect_hole(cx: float, cy: float, hx: float, hy: float, yaw: float = 0.0):
    c, s = math.cos(yaw), math.sin(yaw)

    def inside(x, y):
        u = (x - cx) * c + (y - cy) * s
        v = -(x - cx) * s + (y - cy) * c
        return (np.abs(u) < hx) & (np.abs(v) < hy)

    return inside


def disc_hole(cx: float, cy: float, r: float):
    return lambda x, y: (x - cx) ** 2 + (y - cy) ** 2 < r * r


def cross_hole(cx: float, cy: float, arm_half_length: float, arm_half_width: float):
    a = rect_hole(cx, cy, arm_half_length, arm_half_width)
    b = rect_hole(cx, cy, arm_half_width, arm_half_length)
    return lambda x, y: a(x, y) | b(x, y)
