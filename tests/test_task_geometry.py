"""The batched geometry helpers the tasks share, on batches > 1 (CPU sim runs one env at a time)."""

from __future__ import annotations

import math

import pytest
import torch

from mani_skill.utils.structs.pose import Pose

from ms_graspcorrect.tasks.base import (nearest_symmetric_yaw, quat_yaw, rotate_z, sample_separated_xy,
                                        top_down_grasp, wrap_angle, yaw_quat)


def test_top_down_grasp_axes_and_home_side():
    yaw = torch.linspace(-math.pi, math.pi, 17)
    center = torch.rand(17, 3)
    g = top_down_grasp(center, yaw)
    rot = __import__("pytorch_kinematics").quaternion_to_matrix(g.q)  # (B, 3, 3), columns = TCP axes
    torch.testing.assert_close(rot[:, :, 2], torch.tensor([0.0, 0.0, -1.0]).expand(17, 3), atol=1e-6, rtol=0)
    closing = rot[:, :, 1]
    # Same closing line as asked (up to sign), and always within 90 deg of the home closing axis -y.
    asked = torch.stack([torch.cos(yaw), torch.sin(yaw), torch.zeros_like(yaw)], -1)
    torch.testing.assert_close((closing * asked).sum(-1).abs(), torch.ones(17), atol=1e-5, rtol=0)
    assert torch.all(closing[:, 1] <= 1e-6)
    torch.testing.assert_close(g.p, center)


def test_yaw_round_trip_and_rotation():
    yaw = torch.linspace(-3.0, 3.0, 9)
    torch.testing.assert_close(quat_yaw(yaw_quat(yaw)), yaw, atol=1e-5, rtol=0)
    v = torch.tensor([[1.0, 0.0, 0.5]]).expand(9, 3)
    out = rotate_z(v, yaw)
    torch.testing.assert_close(out[:, 0], torch.cos(yaw))
    torch.testing.assert_close(out[:, 2], torch.full((9,), 0.5))


@pytest.mark.parametrize("period", [math.pi / 2, math.pi])
def test_nearest_symmetric_yaw(period):
    yaw = torch.tensor([0.1, 1.5, -2.9, 3.0])
    out = nearest_symmetric_yaw(yaw, period, 0.0)
    assert torch.all(out.abs() <= period / 2 + 1e-6)
    k = (out - yaw) / period
    torch.testing.assert_close(k, torch.round(k), atol=1e-5, rtol=0)


def test_nearest_symmetric_yaw_continuous_and_per_env_period():
    yaw = torch.tensor([1.0, 1.0])
    out = nearest_symmetric_yaw(yaw, torch.tensor([0.0, math.pi / 2]), torch.tensor([0.2, 0.2]))
    torch.testing.assert_close(out, torch.tensor([0.2, 1.0 - math.pi / 2 * round(0.8 / (math.pi / 2))]))
    assert abs(float(wrap_angle(torch.tensor(3 * math.pi)))) == pytest.approx(math.pi, abs=1e-5)


def test_separated_sampling_respects_distance_and_bounds():
    torch.manual_seed(0)
    xy = sample_separated_xy(64, 4, (-0.1, -0.2), (0.1, 0.2), 0.09)
    assert xy.shape == (64, 4, 2)
    assert torch.all(xy[..., 0].abs() <= 0.1) and torch.all(xy[..., 1].abs() <= 0.2)
    d = torch.cdist(xy, xy) + torch.eye(4) * 10
    assert float(d.min()) >= 0.09
    with pytest.raises(RuntimeError, match="could not place 4 objects 0.5 m apart"):
        sample_separated_xy(2, 4, (0, 0), (0.1, 0.1), 0.5, max_trials=20)


def test_pose_composition_carries_the_grasp_offset():
    """What the expert relies on: T_place = T_obj_goal * T_obj^-1 * T_grasp, batched."""
    b = 5
    obj = Pose.create_from_pq(p=torch.rand(b, 3), q=yaw_quat(torch.rand(b)))
    grasp = top_down_grasp(obj.p + torch.tensor([0.01, 0.0, 0.02]), torch.rand(b))
    goal = Pose.create_from_pq(p=torch.rand(b, 3), q=yaw_quat(torch.rand(b)))
    place = goal * (obj.inv() * grasp)
    # The object, held rigidly, lands exactly on the goal.
    landed = place * (grasp.inv() * obj)
    torch.testing.assert_close(landed.p, goal.p, atol=1e-5, rtol=0)
