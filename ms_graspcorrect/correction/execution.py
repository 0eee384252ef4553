"""Executing a corrected grasp: open, back off, hold, re-approach, descend, settle, close (the
second look between the hold and the re-approach is :mod:`.look_again`).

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
                 back_off: float, descend_steps: int, settle_steps: int, close_steps: int,
                 release_steps: int = 0, retreat: bool = True) -> tuple[torch.Tensor, int]:
    """(T, 8) joint targets for env ``b``, and the step at which the hand has backed off: from
    ``tcp`` back off along the approach and hold there ``release_steps`` (an object the policy's
    fingers pressed on rocks back first), move above ``corrected``, descend, settle, close with
    ``close_cmd``. With ``retreat=False`` the path starts above ``corrected`` (the hand has
    backed off already) and the step returned is 0. Raises ``ValueError`` when the IK fails for
    both wrist turns of the corrected grasp."""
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
        away = [(batch(lifted(tcp)), None, opening)] if retreat else []
        if retreat and release_steps > 0:
            away.append((batch(lifted(tcp)), release_steps, opening))
        return away + [(batch(lifted(m)), None, opening), (batch(m), descend_steps, opening),
                       (batch(m), settle_steps, opening), (batch(m), close_steps, close_cmd)]

    n_away = (1 + (release_steps > 0)) if retreat else 0
    path = plan_joint_path(u.agent, ik, segments(corrected))
    if bool(path.ik_failed[b]):
        # The other wrist turn of the same grasp (pi about the approach axis).
        path = plan_joint_path(u.agent, ik, segments(corrected @ np.diag([-1.0, -1.0, 1.0, 1.0])))
        if bool(path.ik_failed[b]):
            raise ValueError("the corrected grasp is unreachable (IK failed for both wrist turns)")
    return path.targets[:, b].cpu(), (int(path.segment_ends[n_away - 1]) if n_away else 0)


def check_correction(corrected: np.ndarray, tcp: np.ndarray, config) -> tuple[float, float, str]:
    """(shift mm, turn deg, why it is refused or "") of a corrected pose against the policy's TCP
    and ``config``'s bounds: not finite, too far (``max_shift``, ``max_turn_deg``), or too close to
    be worth a re-grasp (``min_shift`` and ``min_turn_deg``: ``already-stable``)."""
    c = config
    if not np.isfinite(corrected).all():
        return float("nan"), float("nan"), "the corrected pose is not finite"
    shift = round(float(np.linalg.norm(corrected[:3, 3] - tcp[:3, 3])) * 1000, 2)
    turn = round(turn_deg(corrected, tcp), 2)
    if shift > c.max_shift * 1000 or turn > c.max_turn_deg:
        return shift, turn, (f"the corrected grasp is too far from the policy's: {shift:.0f} mm, {turn:.0f} deg "
                             f"(bounds {c.max_shift * 1000:.0f} mm, {c.max_turn_deg:.0f} deg)")
    if shift < c.min_shift * 1000 and turn < c.min_turn_deg:
        return shift, turn, (f"already-stable: the corrected grasp is within {c.min_shift * 1000:.0f} mm and "
                             f"{c.min_turn_deg:.0f} deg of the policy's ({shift:.1f} mm, {turn:.1f} deg)")
    return shift, turn, ""


def turn_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle (deg) between two (4, 4) poses' rotations."""
    return float(np.degrees(np.arccos(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1))))
