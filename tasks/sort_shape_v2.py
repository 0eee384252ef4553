"""SortShape-v2: RLBench's five shapes at its size, through exact holes in a shape sorter's lid.

Compared with ``rlbench/tasks/place_shape_in_shape_sorter.py`` (stepjam/RLBench): the same five
shapes, ``cube, cylinder, triangular prism, star, moon``, one of them named (the variation), and
RLBench's four instructions. RLBench's cube is 20.89 mm (RoboVerse's port of the task gives its
size; RLBench's scene file is binary); every shape here is about as wide and as tall. The star
(5 points, 13 / 6.5 mm) and the crescent moon are unions of convex prisms (``prisms``), and
the lid's holes are their outlines grown by 3 mm a side, cut exactly (no grid), so each shape goes
through its own hole only, and only turned to within a few degrees of the hole
(``docs/tasks.md`` has the measured tolerances).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sapien
import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from . import builders, prisms
from .base import GraspTaskEnv, nearest_symmetric_yaw, quat_yaw, rotate_z, top_down_grasp, yaw_quat
from .sort_shape import inside_sorter, place_beside_sorter

HEIGHT = 0.0209  # RLBench's cube, 20.89 mm; every shape is as tall
CLEARANCE = 0.003  # per side, across every edge of a hole
CUBE = 0.0209
CYLINDER_R = 0.01045
TRIANGLE_SIDE = 0.024
STAR_OUTER, STAR_INNER = 0.013, 0.0065
MOON_R, MOON_INNER_R, MOON_BITE = 0.012, 0.009, 0.007  # outer disc, bitten by a disc 7 mm to +x
ROUND = 48  # polygon vertices of a round shape's outline
HOLE_ROUND = 16  # and of a round hole's (circumscribed: 0.3 mm more clearance at its vertices)
CORNER = 0.0015  # radius of the cube's, the triangle's and the star's moulded corners


@dataclass(frozen=True)
class Shape:
    """A footprint in the shape's own frame (its area centroid at the origin)."""

    pieces: list  # convex polygons whose union is the footprint
    hole: np.ndarray  # the hole's outline, star-shaped about ``hole_center``
    hole_center: np.ndarray
    bite: list  # convex pieces put back inside the hole's outline (the moon's lens)
    symmetry: float  # period of the footprint's yaw symmetry (0: any yaw)
    grasp_yaw: float  # a closing direction through ``grasp_point``, in the shape's frame
    grasp_period: float  # period of the closing lines that are as good (0: any)
    color: tuple
    grasp_point: tuple = (0.0, 0.0)


def _moon() -> tuple[list, np.ndarray, list, np.ndarray]:
    """The crescent as quads between its outer and inner arcs, its hole's outline, its lens, and
    the shift that puts its centroid at the origin."""
    R, r, d = MOON_R, MOON_INNER_R, MOON_BITE
    tip_x = (R * R - r * r + d * d) / (2 * d)
    tip_y = math.sqrt(R * R - tip_x * tip_x)
    n = 12
    outer_a = np.linspace(math.atan2(tip_y, tip_x), 2 * math.pi - math.atan2(tip_y, tip_x), n + 1)
    inner_a = np.linspace(math.atan2(tip_y, tip_x - d), 2 * math.pi - math.atan2(tip_y, tip_x - d), n + 1)
    outer = np.stack([R * np.cos(outer_a), R * np.sin(outer_a)], -1)
    inner = np.stack([d + r * np.cos(inner_a), r * np.sin(inner_a)], -1)
    pieces = []
    for k in range(n):
        quad = np.array([outer[k], outer[k + 1], inner[k + 1], inner[k]])
        keep = np.linalg.norm(quad - np.roll(quad, 1, 0), axis=1) > 1e-9  # the tips' quads are triangles
        pieces.append(quad[keep])
    shift = -prisms.union_centroid(pieces)
    c = CLEARANCE
    hole = prisms.regular_polygon(R + c, HOLE_ROUND, circumscribed=True)
    lens = prisms.convex_intersection(prisms.regular_polygon(r - c, HOLE_ROUND) + [d, 0.0], hole)
    return [p + shift for p in pieces], hole + shift, [lens + shift], shift


def shapes() -> dict[str, Shape]:
    """RLBench's five shapes, in its order (``SHAPE_NAMES``)."""
    c, zero = CLEARANCE, np.zeros(2)
    # The holes follow the sharp outlines (the clearance is exact across every edge and larger at
    # the rounded corners): rounded holes cut the lid into slivers, and PhysX's contacts against
    # slivers threw shapes out of their holes.
    cube = prisms.square(CUBE / 2)
    tri = prisms.regular_polygon(TRIANGLE_SIDE / math.sqrt(3), 3)  # a vertex on +x
    star = prisms.star_polygon(STAR_OUTER, STAR_INNER)
    moon, moon_hole, lens, moon_centre = _moon()
    return {
        "cube": Shape([prisms.round_corners(cube, CORNER)], prisms.offset_polygon(cube, c), zero, [], math.pi / 2, math.pi / 2,
                      math.pi / 2, (0.0, 0.85, 1.0, 1.0)),
        "cylinder": Shape([prisms.regular_polygon(CYLINDER_R, ROUND)], prisms.regular_polygon(CYLINDER_R + c, HOLE_ROUND, circumscribed=True),
                          zero, [], 0.0, 0.0, 0.0, (0.1, 0.7, 0.2, 1.0)),
        # Closed along a median (one jaw on a face, one on the opposite corner): through the centroid.
        "triangular prism": Shape([prisms.round_corners(tri, CORNER)], prisms.offset_polygon(tri, c), zero, [], 2 * math.pi / 3, 0.0,
                                  math.pi / 3, (0.9, 0.1, 0.1, 1.0)),
        # Along a median: one jaw on a point, the other across the two opposite points.
        "star": Shape(prisms.star_pieces(prisms.round_corners(star, CORNER)), prisms.offset_polygon(star, c), zero, [], 2 * math.pi / 5,
                      0.0, math.pi / 5, (0.95, 0.8, 0.1, 1.0)),
        # Across its horns through the outer arc's centre, where the jaws meet the arc square on
        # (through the centroid they met it 19 deg askew and the moon turned in the hand; from its
        # back to its horns' ends a 17.5 mm pad went into its 17.9 mm mouth and carried it off).
        "moon": Shape(moon, moon_hole, moon_centre, lens, 2 * math.pi, math.pi / 2, math.pi, (0.6, 0.2, 0.8, 1.0),
                      grasp_point=tuple(moon_centre)),
    }


SHAPES = shapes()


@register_env("SortShape-v2", max_episode_steps=250)
class SortShapeV2Env(GraspTaskEnv):
    """
    **Task Description:**
    Mirrors RLBench *place shape in shape sorter* at its shapes and sizes. Five 2.09 cm tall
    shapes (cube, cylinder, triangular prism, star, crescent moon) stand on the table beside a
    closed sorter box whose lid has one hole per shape, the shape's outline grown by 3 mm a side.
    Put the named shape through its hole: a star or a moon goes in only turned to its hole.

    **Randomizations:**
    - the xy position and yaw of every shape; the sorter's xy position and yaw (+-20 deg)
    - which shape is the target (the variation); the instruction's wording (RLBench's 4)

    **Success Conditions:**
    - the target shape is inside the sorter box, below its lid
    - the shape is static and not grasped
    """

    VARIATIONS = tuple(SHAPES)
    DESCRIPTIONS = (  # RLBench's four
        "put the {variation} in the shape sorter",
        "pick up the {variation} and put it in the sorter",
        "place the {variation} into its slot in the shape sorter",
        "slot the {variation} into the shape sorter",
    )
    SORTER_HALF = (0.125, 0.05)
    # The lid 4.5 cm up (v1's 7.5): grasping a 2 cm shape, the hand's underside is 5.3 cm over the
    # table and 20 cm wide, and it came down on a taller sorter 8 cm away.
    LID_Z, LID_T = 0.045, 0.01
    HOLE_PITCH = 0.046  # the holes' centres along the lid's x, one square cell each
    DENSITY = 1500.0  # 7-14 g a shape
    # At the scene's 15 the Panda's grip sank 1-4 mm into a shape, which turned or slid in the
    # hand and was kicked sideways when let go; at 60, 0.2-0.5 mm.
    SOLVER_ITERATIONS = 60
    GRASP_DEPTH = 0.005  # the TCP this far below a shape's top: the fingertips 6.6 mm above its base

    def _build_objects(self):
        self.shapes = []
        for i, (name, shape) in enumerate(SHAPES.items()):
            b = self.scene.create_actor_builder()
            prisms.add_prisms(b, shape.pieces, -HEIGHT / 2, HEIGHT / 2, shape.color, density=self.DENSITY)
            b.initial_pose = sapien.Pose(p=[0, 0, 1.0 + i * 0.1])
            actor = b.build(name=name.replace(" ", "_"))
            for body in actor._bodies:
                body.solver_position_iterations = self.SOLVER_ITERATIONS
            self.shapes.append(actor)
        self.sorter = self._build_sorter()

    def _build_sorter(self):
        hx, hy = self.SORTER_HALF
        z0, z1 = self.LID_Z - self.LID_T, self.LID_Z
        half = self.HOLE_PITCH / 2
        lid = []
        for k, shape in enumerate(SHAPES.values()):
            cell = np.array([(k - 2) * self.HOLE_PITCH, 0.0])
            lid += [p + cell for p in prisms.cell_minus_hole(half, shape.hole - shape.hole_center)]
            lid += [p - shape.hole_center + cell for p in shape.bite]
        end = 2.5 * self.HOLE_PITCH
        zc, t = (z0 + z1) / 2, self.LID_T / 2
        rims = [builders.Box((0, (hy + half) / 2, zc), (hx, (hy - half) / 2, t)), builders.Box((0, -(hy + half) / 2, zc), (hx, (hy - half) / 2, t)),
                builders.Box(((hx + end) / 2, 0, zc), ((hx - end) / 2, half, t)), builders.Box((-(hx + end) / 2, 0, zc), ((hx - end) / 2, half, t))]
        wall_h, w = z0 / 2, 0.005
        walls = [builders.Box((hx - w, 0, wall_h), (w, hy, wall_h)), builders.Box((-hx + w, 0, wall_h), (w, hy, wall_h)),
                 builders.Box((0, hy - w, wall_h), (hx, w, wall_h)), builders.Box((0, -hy + w, wall_h), (hx, w, wall_h))]
        colour = (0.55, 0.4, 0.3, 1.0)
        b = self.scene.create_actor_builder()
        builders.add_boxes(b, rims + walls, colour)
        prisms.add_prisms(b, lid, z0, z1, colour)
        b.initial_pose = sapien.Pose(p=[0, 2.0, 0])
        return b.build_kinematic(name="shape_sorter")

    def _place_objects(self, env_idx, options):
        place_beside_sorter(self.sorter, self.shapes, len(env_idx), HEIGHT / 2, 0.07, 2 * math.pi)

    def _target_actors(self):
        return self.shapes, self.variation_index

    def _per_shape(self, field: str) -> torch.Tensor:
        values = torch.tensor([getattr(s, field) for s in SHAPES.values()], dtype=torch.float32, device=self.device)
        return values[self.variation_index]

    def reference_grasp(self) -> Pose:
        pose = self.target_actor_pose
        yaw = quat_yaw(pose.q)
        points = torch.tensor([[*s.grasp_point, 0.0] for s in SHAPES.values()], dtype=torch.float32, device=self.device)
        center = pose.p + rotate_z(points[self.variation_index], yaw)
        center[:, 2] += HEIGHT / 2 - self.GRASP_DEPTH
        closing = yaw + self._per_shape("grasp_yaw")
        return top_down_grasp(center, nearest_symmetric_yaw(closing, self._per_shape("grasp_period"), -math.pi / 2))

    def hole_pose(self, shape: torch.Tensor | None = None) -> Pose:
        """World pose a shape's frame has when it sits in its hole, its base at the lid's top
        (``shape``: (B,) indices; the target by default)."""
        k = self.variation_index if shape is None else shape
        centres = torch.tensor(np.stack([s.hole_center for s in SHAPES.values()]), dtype=torch.float32, device=self.device)
        local = torch.zeros(len(k), 3, device=self.device)
        local[:, 0] = (k.to(self.device).float() - 2) * self.HOLE_PITCH - centres[k, 0]
        local[:, 1] = -centres[k, 1]
        local[:, 2] = self.LID_Z + HEIGHT / 2
        sorter = self.sorter.pose
        return Pose.create_from_pq(p=sorter.p + rotate_z(local, quat_yaw(sorter.q)), q=sorter.q)

    def placement_waypoints(self):
        hole = self.hole_pose()
        # Turn the shape the least that matches its hole.
        q = yaw_quat(nearest_symmetric_yaw(quat_yaw(hole.q), self._per_shape("symmetry"), quat_yaw(self.target_actor_pose.q)))
        dz = lambda h: torch.tensor([0, 0, h], device=self.device)  # noqa: E731
        # Over the hole, 4 mm over the lid, then the base 3 mm into the hole, and let go (the
        # fingertips stay 3.6 mm over the lid): the hole's walls keep the shape from turning as the
        # jaws open. Let go 2 mm over the lid instead, a moon turned 11 deg and jammed.
        return [Pose.create_from_pq(p=hole.p + dz(h), q=q) for h in (0.04, 0.004, -0.003)]

    def _is_placed(self):
        return inside_sorter(self.target_actor_pose, self.sorter.pose, self.SORTER_HALF, self.LID_Z - self.LID_T - HEIGHT / 2 + 0.005)
