"""Pose algebra on action vectors: quaternions (wxyz), relative corrections, grasp-accuracy metrics.

An action's pose is ``[p (3), q wxyz (4)]`` of the TCP in the robot-base frame. A *correction*
from the current pose ``a`` to a target ``a*`` is ``[R(q)^T (p* - p), q^-1 q*]``: the position
delta in the current TCP frame and the rotation delta, with the sign chosen so that w >= 0
(q and -q are the same rotation).
"""

from __future__ import annotations

import torch


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([aw * bw - ax * bx - ay * by - az * bz,
                        aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx,
                        aw * bz + ax * by - ay * bx + az * bw], -1)


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    return q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=q.dtype, device=q.device)


def quat_normalize(q: torch.Tensor) -> torch.Tensor:
    return q / q.norm(dim=-1, keepdim=True).clamp(min=1e-8)


def quat_canonical(q: torch.Tensor) -> torch.Tensor:
    """The sign of ``q`` with w >= 0."""
    return torch.where(q[..., :1] < 0, -q, q)


def quat_align(q: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """The sign of ``q`` closer to ``ref`` (positive dot product)."""
    return torch.where((q * ref).sum(-1, keepdim=True) < 0, -q, q)


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2 * torch.cross(u, v, dim=-1)
    return v + w * t + torch.cross(u, t, dim=-1)


def quat_angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Rotation angle (rad) between unit quaternions, sign-invariant."""
    d = (quat_normalize(a) * quat_normalize(b)).sum(-1).abs().clamp(max=1.0)
    return 2 * torch.arccos(d)


def relative(current: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(..., 7) correction from ``current`` to ``target`` poses (both (..., >=7))."""
    p, q = current[..., :3], quat_normalize(current[..., 3:7])
    pt, qt = target[..., :3], quat_normalize(target[..., 3:7])
    dp = quat_rotate(quat_conj(q), pt - p)
    dq = quat_canonical(quat_mul(quat_conj(q), qt))
    return torch.cat([dp, dq], -1)


def compose(current: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    """(..., 7) absolute pose of ``current`` moved by the correction ``delta`` (inverse of
    :func:`relative`); the delta's quaternion is normalised first."""
    p, q = current[..., :3], quat_normalize(current[..., 3:7])
    dq = quat_normalize(delta[..., 3:7])
    return torch.cat([p + quat_rotate(q, delta[..., :3]), quat_canonical(quat_mul(q, dq))], -1)


def pose_errors(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Position error (m) and rotation error (deg) between (..., >=7) poses."""
    pos = (pred[..., :3] - target[..., :3]).norm(dim=-1)
    rot = torch.rad2deg(quat_angle(pred[..., 3:7], target[..., 3:7]))
    return pos, rot


def squared_distance(pred: torch.Tensor, target: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """The paper's squared Euclidean distance of the 7-d pose vector, each dimension divided by
    ``scale`` (7,); the predicted quaternion takes the target's sign first."""
    pred = torch.cat([pred[..., :3], quat_align(quat_normalize(pred[..., 3:7]), target[..., 3:7])], -1)
    return (((pred - target[..., :7]) / scale) ** 2).sum(-1)
