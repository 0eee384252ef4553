"""SortShape-v1: put a named shape through the matching hole of a shape sorter."""

from __future__ import annotations

import math

import sapien
import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from . import builders
from .base import GraspTaskEnv, nearest_symmetric_yaw, place_fixture, quat_yaw, rotate_z, sample_separated_xy, top_down_grasp, yaw_quat

CLEARANCE = 0.004  # per side, between a shape and its hole
HALF_H = 0.02  # every shape is 4 cm tall
# name: (colour, symmetry period of its footprint, hole x in the sorter frame)
SHAPES = {
    "cube": ((0.85, 0.1, 0.1, 1.0), math.pi / 2, -0.09),
    "cylinder": ((0.1, 0.7, 0.2, 1.0), 0.0, -0.03),
    "cross": ((0.1, 0.25, 0.85, 1.0), math.pi / 2, 0.03),
    "bar": ((0.9, 0.8, 0.1, 1.0), math.pi, 0.09),
}
CUBE_HALF, CYL_R = 0.016, 0.016
CROSS_LEN, CROSS_W = 0.022, 0.008
BAR_LEN, BAR_W = 0.026, 0.011


def _shape_boxes(name: str) -> list[builders.Box]:
    h = HALF_H
    if name == "cube":
        return [builders.Box((0, 0, 0), (CUBE_HALF, CUBE_HALF, h))]
    if name == "cross":
        return [builders.Box((0, 0, 0), (CROSS_LEN, CROSS_W, h)), builders.Box((0, 0, 0), (CROSS_W, CROSS_LEN, h))]
    if name == "bar":
        return [builders.Box((0, 0, 0), (BAR_LEN, BAR_W, h))]
    raise KeyError(name)


def _hole(name: str, x: float):
    c = CLEARANCE
    return {
        "cube": lambda: builders.rect_hole(x, 0, CUBE_HALF + c, CUBE_HALF + c),
        "cylinder": lambda: builders.disc_hole(x, 0, CYL_R + c),
        "cross": lambda: builders.cross_hole(x, 0, CROSS_LEN + c, CROSS_W + c),
        "bar": lambda: builders.rect_hole(x, 0, BAR_LEN + c, BAR_W + c),
    }[name]()


@register_env("SortShape-v1", max_episode_steps=200)
class SortShapeEnv(GraspTaskEnv):
    """
    **Task Description:**
    Mirrors RLBench *place shape in shape sorter*. Four 4 cm tall shapes (cube, cylinder, cross,
    bar) stand on the table beside a closed sorter box whose lid has one matching hole per shape,
    4 mm wider than the shape on every side. Put the named shape through its hole.

    **Randomizations:**
    - the xy position and yaw of every shape; the sorter's xy position and yaw
    - which shape is the target (the variation); the instruction's wording (3 templates)

    **Success Conditions:**
    - the target shape is inside the sorter box, below its lid
    - the shape is static and not grasped
    """

    VARIATIONS = tuple(SHAPES)
    DESCRIPTIONS = (
        "put the {variation} in the shape sorter",
        "pick up the {variation} and put it in the sorter",
        "place the {variation} into the shape sorter",
    )
    SORTER_HALF = (0.13, 0.055)
    LID_Z, LID_T = 0.075, 0.01

    def _build_objects(self):
        self.shapes = []
        for i, (name, (color, _, _)) in enumerate(SHAPES.items()):
            b = self.scene.create_actor_builder()
            if name == "cylinder":
                builders.add_upright_cylinder(b, CYL_R, HALF_H, 0.0, color, density=500.0)
            else:
                builders.add_boxes(b, _shape_boxes(name), color, density=500.0)
            b.initial_pose = sapien.Pose(p=[0, 0, 1.0 + i * 0.1])
            self.shapes.append(b.build(name=name))
        hx, hy = self.SORTER_HALF
        holes = [_hole(n, x) for n, (_, _, x) in SHAPES.items()]
        lid = builders.holed_plate_boxes(2 * hx, 2 * hy, self.LID_T, holes, cell=0.0015, z=self.LID_Z - self.LID_T / 2)
        wall_h = (self.LID_Z - self.LID_T) / 2
        t = 0.005
        walls = [
            builders.Box((hx - t, 0, wall_h), (t, hy, wall_h)), builders.Box((-hx + t, 0, wall_h), (t, hy, wall_h)),
            builders.Box((0, hy - t, wall_h), (hx, t, wall_h)), builders.Box((0, -hy + t, wall_h), (hx, t, wall_h)),
        ]
        self.sorter = builders.build_from_boxes(self.scene, "shape_sorter", lid + walls, (0.55, 0.4, 0.3, 1.0))

    def _place_objects(self, env_idx, options):
        place_beside_sorter(self.sorter, self.shapes, len(env_idx), HALF_H, 0.075, math.pi)

    def _target_actors(self):
        return self.shapes, self.variation_index

    def _symmetry(self) -> torch.Tensor:
        periods = torch.tensor([v[1] for v in SHAPES.values()], device=self.device)
        return periods[self.variation_index]

    def reference_grasp(self) -> Pose:
        pose = self.target_actor_pose
        center = pose.p.clone()
        center[:, 2] += HALF_H - 0.01
        yaw = quat_yaw(pose.q)
        # Close across the shape's local y (the bar's narrow side); a cylinder from any side.
        return top_down_grasp(center, nearest_symmetric_yaw(yaw + math.pi / 2, self._symmetry(), -math.pi / 2))

    def _hole_pose(self) -> Pose:
        sorter = self.sorter.pose
        hx = torch.tensor([v[2] for v in SHAPES.values()], device=self.device)[self.variation_index]
        local = torch.stack([hx, torch.zeros_like(hx), torch.full_like(hx, self.LID_Z)], -1)
        return Pose.create_from_pq(p=sorter.p + rotate_z(local, quat_yaw(sorter.q)), q=sorter.q)

    def placement_waypoints(self):
        hole = self._hole_pose()
        # Turn the shape the least that matches its hole.
        q = yaw_quat(nearest_symmetric_yaw(quat_yaw(hole.q), self._symmetry(), quat_yaw(self.target_actor_pose.q)))
        dz = lambda h: torch.tensor([0, 0, HALF_H + h], device=self.device)  # noqa: E731
        # Lower the shape 12 mm into its hole before letting go (the fingertips, 1 cm below the
        # TCP, stay 8 mm above the lid), so it cannot tip over on the hole's edge.
        return [Pose.create_from_pq(p=hole.p + dz(h), q=q) for h in (0.06, 0.005, -0.012)]

    def _is_placed(self):
        return inside_sorter(self.target_actor_pose, self.sorter.pose, self.SORTER_HALF, self.LID_Z - self.LID_T - HALF_H + 0.005)


def place_beside_sorter(sorter, shapes, b: int, z: float, min_dist: float, max_yaw: float) -> None:
    """Put the sorter on one side of the table (+-20 deg) and ``shapes`` on the other, ``min_dist``
    apart, their centres at height ``z``, each turned at random in ``[0, max_yaw)``."""
    side = place_fixture(sorter, b, (-0.02, 0.05), (0.14, 0.17), 20.0)
    xy = sample_separated_xy(b, len(shapes), (-0.12, 0.0), (0.12, 0.14), min_dist)
    xy[:, :, 1] *= -side[:, None]
    for i, shape in enumerate(shapes):
        p = torch.cat([xy[:, i], torch.full((b, 1), z)], -1)
        shape.set_pose(Pose.create_from_pq(p=p, q=yaw_quat(torch.rand(b) * max_yaw)))


def inside_sorter(obj: Pose, sorter: Pose, half_xy, below: float) -> torch.Tensor:
    """(B,) bool: the object's centre within the sorter box's footprint (``half_xy``) and lower
    than ``below`` over the box's base."""
    rel = rotate_z(obj.p - sorter.p, -quat_yaw(sorter.q))
    return (rel[:, 0].abs() < half_xy[0]) & (rel[:, 1].abs() < half_xy[1]) & (rel[:, 2] < below)

