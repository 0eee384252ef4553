"""Turn planned joint targets into actions of the env's control mode.

The hook plans every corrective motion as joint targets (IK-checked, batched); each step, the
targets of that step become an action for whatever controller the env runs, computed from the
robot's current state so that delta controllers track the plan.
"""

from __future__ import annotations

import torch
from mani_skill.utils.geometry.rotation_conversions import matrix_to_euler_angles

from ms_graspcorrect.kinematics import PandaIK, quat_to_matrix

#: Control modes the hook can drive (arm part; the gripper is the last action dimension).
SUPPORTED_CONTROL_MODES = ("pd_joint_pos", "pd_joint_delta_pos", "pd_ee_pose", "pd_ee_delta_pose")
# ManiSkill's Panda: joint deltas and EE deltas are normalised to [-1, 1] over +-0.1 (rad, m, rad).
_DELTA_LIMIT = 0.1


def check_control_mode(env) -> str:
    mode = env.unwrapped.control_mode
    if mode not in SUPPORTED_CONTROL_MODES:
        raise ValueError(f"GraspCorrect drives the control modes {', '.join(SUPPORTED_CONTROL_MODES)}; "
                         f"this env runs {mode!r}")
    return mode


def control_action(env, ik: PandaIK, targets: torch.Tensor) -> torch.Tensor:
    """(B, A) action of ``env``'s control mode that moves towards ``targets`` (B, 8): 7 arm joints and
    the gripper command."""
    u = env.unwrapped
    mode = u.control_mode
    targets = targets.to(ik.device)
    q_arm, grip = targets[:, :7], targets[:, 7:8]
    if mode == "pd_joint_pos":
        arm = q_arm
    elif mode == "pd_joint_delta_pos":
        now = u.agent.robot.get_qpos()[:, :7].to(ik.device)
        arm = ((q_arm - now) / _DELTA_LIMIT).clamp(-1, 1)
    else:
        p_t, r_t = ik.forward(q_arm)  # robot-base frame
        if mode == "pd_ee_pose":
            arm = torch.cat([p_t, matrix_to_euler_angles(r_t, "XYZ")], -1)
        else:  # pd_ee_delta_pose: root-frame translation, root-aligned rotation delta
            tcp = u.agent.robot.pose.inv() * u.agent.tcp.pose
            p_now, r_now = tcp.p.to(ik.device), quat_to_matrix(tcp.q.to(ik.device))
            d_rot = matrix_to_euler_angles(r_t @ r_now.transpose(1, 2), "XYZ") / _DELTA_LIMIT
            # mani-skill 3.0.1 scales the rotation part by rot_lower (= -0.1) after clipping its
            # norm to 1: the sign is flipped and the norm, not each component, is bounded.
            d_rot = -d_rot / d_rot.norm(dim=-1, keepdim=True).clamp(min=1.0)
            arm = torch.cat([((p_t - p_now) / _DELTA_LIMIT).clamp(-1, 1), d_rot], -1)
    return torch.cat([arm, grip], -1).to(u.device)
