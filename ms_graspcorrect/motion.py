"""TCP paths to joint targets: the motion planning the experts and the correction hook share.

A path is a list of segments ``(target TCP pose in the world, steps or None, gripper command)``.
Each segment is cut into IK key points (batched pytorch-kinematics IK, warm-started from the
previous key) and the joints are interpolated between keys with a smoothstep, one target per
control step. ``steps=None`` sizes a segment from its length and turn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ms_graspcorrect.kinematics import PandaIK, matrix_to_quat


@dataclass
class JointPath:
    """``targets`` (T, B, 8): 7 arm joint targets and the gripper command per control step;
    ``ik_failed`` (B,) bool; ``segment_ends``: the step count at the end of each segment."""

    targets: torch.Tensor
    ik_failed: torch.Tensor
    segment_ends: list[int]


def plan_joint_path(agent, ik: PandaIK, segments, step_length: float = 0.012, ik_spacing: float = 0.02,
                    start_qpos: torch.Tensor | None = None) -> JointPath:
    """Joint targets that take the TCP of ``agent`` along ``segments`` from where it is now."""
    base_inv = agent.robot.pose.inv()
    if start_qpos is None:
        qpos = agent.robot.get_qpos()[:, :7].to(ik.device)
        tcp = base_inv * agent.tcp.pose
        p_prev, q_prev = tcp.p.to(ik.device), tcp.q.to(ik.device)
    else:
        qpos = start_qpos.to(ik.device)
        p_prev, r_prev = ik.forward(qpos)
        q_prev = matrix_to_quat(r_prev)
    steps, failed = [], torch.zeros(qpos.shape[0], dtype=torch.bool, device=ik.device)
    ends = []
    for target, n, grip in segments:
        tb = base_inv * target
        p1, q1 = tb.p.to(ik.device), tb.q.to(ik.device)
        dist = float((p1 - p_prev).norm(dim=-1).max())
        ang = float(quat_angle(q_prev, q1).max())
        if n is None:
            n = max(4, math.ceil(max(dist / step_length, ang / 0.1)))
        keys = max(1, math.ceil(max(dist / ik_spacing, ang / 0.2)))
        q_keys = [qpos]
        for j in range(1, keys + 1):
            a = j / keys
            res = ik.solve(p_prev + a * (p1 - p_prev), slerp(q_prev, q1, a), q_keys[-1])
            failed |= ~res.converged
            q_keys.append(res.qpos)
        grip = torch.as_tensor(grip, dtype=qpos.dtype, device=qpos.device).reshape(-1, 1).expand(qpos.shape[0], 1)
        for s in range(1, n + 1):
            x = _smoothstep(s / n) * keys
            i = min(int(x), keys - 1)
            qs = q_keys[i] + (x - i) * (q_keys[i + 1] - q_keys[i])
            steps.append(torch.cat([qs, grip], -1))
        ends.append(len(steps))
        qpos, p_prev, q_prev = q_keys[-1], p1, q1
    return JointPath(torch.stack(steps, 0), failed, ends)


def _smoothstep(x: float) -> float:
    return x * x * (3 - 2 * x)


def quat_angle(q0: torch.Tensor, q1: torch.Tensor) -> torch.Tensor:
    """(B,) angle (rad) between two batches of wxyz quaternions."""
    d = (q0 * q1).sum(-1).abs().clamp(max=1.0)
    return 2 * torch.arccos(d)


def slerp(q0: torch.Tensor, q1: torch.Tensor, a: float) -> torch.Tensor:
    d = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(d < 0, -q1, q1)
    d = d.abs().clamp(max=1.0)
    theta = torch.arccos(d)
    small = theta < 1e-4
    s = torch.sin(theta).clamp(min=1e-8)
    w0 = torch.where(small, 1 - a, torch.sin((1 - a) * theta) / s)
    w1 = torch.where(small, torch.full_like(theta, a), torch.sin(a * theta) / s)
    q = w0 * q0 + w1 * q1
    return q / q.norm(dim=-1, keepdim=True)
