"""Executing a corrected grasp: open, back off, re-approach, descend, settle, close.

The path is planned as joint targets with batched pytorch-kinematics IK (:mod:`ms_graspcorrect.motion`)
for the whole batch at once (envs other than ``b`` hold their present pose) and later sent, one a
step, as actions of the env's control mode (:mod:`.control`).
"""

from __future__ import annotations

import numpy as np
import torch

from ms_graspcorrect.kinematics import matrix_to_quat
from ms_graspcorrect.motion import plan_joint_path


def plan_regrasp(env, ik, b: int, tcp: np.ndarray, corrected: np.ndarray, opening: float, close_cmd: float,
                 back_off: float, descend_steps: int, settle_steps: int, close_steps: int) -> torch.Tensor:
    """(T, 8) joint targets for env ``b``: from ``tcp`` back off along the approach, move above
    ``corrected``, descend, settle, close with ``close_cmd``. Raises ``ValueError`` when the IK
    fails for both wrist turns of the corrected grasp."""
    from mani_skill.utils.structs.pose import Pose

    u = env.unwrapped
    now = u.agent.tcp.pose.to_transformation_matrix().cpu().numpy().astype(np.float64)

    def lifted(m: np.ndarray) -> np.ndarray:
        out = m.copy()
        out[:3, 3] -= back_off * m[:3, 2]  # back along the approach axis
        return out

    def batch(m_b: np.ndarray) -> Pose:
        ms = now.copy()
        ms[b] = m_b
        q = matrix_to_quat(torch.as_tensor(ms[:, :3, :3]))
        return Pose.create_from_pq(p=torch.as_tensor(ms[:, :3, 3], dtype=torch.float32), q=q.float())

    def segments(m: np.ndarray) -> list:
        return [(batch(lifted(tcp)), None, opening), (batch(lifted(m)), None, opening),
                (batch(m), descend_steps, opening), (batch(m), settle_steps, opening), (batch(m), close_steps, close_cmd)]

    path = plan_joint_path(u.agent, ik, segments(corrected))
    if bool(path.ik_failed[b]):
        # The other wrist turn of the same grasp (pi about the approach axis).
        path = plan_joint_path(u.agent, ik, segments(corrected @ np.diag([-1.0, -1.0, 1.0, 1.0])))
        if bool(path.ik_failed[b]):
            raise ValueError("the corrected grasp is unreachable (IK failed for both wrist turns)")
    return path.targets[:, b].cpu()


def turn_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle (deg) between two (4, 4) poses' rotations."""
    return float(np.degrees(np.arccos(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1))))
