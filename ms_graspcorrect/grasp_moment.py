"""Run an expert up to its grasp moment t(g) and record what the later stages need there.

The grasp moment is the first control step at which the expert commands the jaws to close: the
arm stands at the executed grasp pose with the jaws still open. :func:`run_to_grasp` records the
hand-camera frames at t(g) and t(g) - W, the TCP pose and the joint positions;
:func:`finger_pads` gives the pads' positions (after closing, the reference contacts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ms_graspcorrect.cameras import PRE_GRASP_WINDOW, CameraFrame, capture

HAND_CAMERA = "hand_camera"


@dataclass
class GraspMoment:
    """The robot and its hand camera at the grasp moment t(g), for env 0.

    Attributes:
        frame: hand-camera frame at t(g) (batch axis of 1).
        pre_frame: hand-camera frame at t(g) - W, or ``None`` when not asked for.
        tcp_world: (4, 4) TCP pose in the world at t(g).
        action: (8,) the grasp action in the paper's form: TCP position (m) and quaternion (wxyz)
            in the robot-base frame, and the gripper state (1 open).
        qpos: (9,) joint positions at t(g).
        grasp_step: t(g) in control steps from the reset.
    """

    frame: CameraFrame
    pre_frame: CameraFrame | None
    tcp_world: np.ndarray
    action: np.ndarray
    qpos: np.ndarray
    grasp_step: int


def tcp_action(env) -> np.ndarray:
    """(8,) [position, quaternion wxyz] of the TCP in the robot-base frame, and gripper 1 (open)."""
    agent = env.unwrapped.agent
    pose = agent.robot.pose.inv() * agent.tcp.pose
    return np.concatenate([pose.p[0].cpu().numpy(), pose.q[0].cpu().numpy(), [1.0]]).astype(np.float32)


def run_to_grasp(env, expert, seed: int, pre_frame: bool = True) -> GraspMoment:
    """Reset ``env`` with ``seed``, plan ``expert`` and step it to its grasp moment.

    Renders only the hand camera, and only at t(g) - W (if ``pre_frame``) and t(g).
    """
    env.reset(seed=seed)
    expert.reset(seed)
    pre = None
    for t in range(expert.grasp_step):
        if pre_frame and t == expert.grasp_step - PRE_GRASP_WINDOW:
            pre = capture(env, [HAND_CAMERA])[HAND_CAMERA]
        env.step(expert.act())
    agent = env.unwrapped.agent
    return GraspMoment(
        frame=capture(env, [HAND_CAMERA])[HAND_CAMERA],
        pre_frame=pre,
        tcp_world=agent.tcp.pose.to_transformation_matrix()[0].cpu().numpy(),
        action=tcp_action(env),
        qpos=agent.robot.get_qpos()[0].cpu().numpy(),
        grasp_step=expert.grasp_step,
    )


def finger_pads(env) -> np.ndarray:
    """(2, 3) world positions of the two finger pads of env 0 (left = finger1)."""
    agent = env.unwrapped.agent
    # The pad frames of panda_v2.urdf: 4.55 cm along each finger link's z, on its inner face
    # (the finger joint value is half the gap between the pads).
    pads = []
    for link in (agent.finger1_link, agent.finger2_link):
        m = link.pose.to_transformation_matrix()[0].cpu().numpy()
        pads.append(m[:3, 3] + 0.0455 * m[:3, 2])
    return np.stack(pads)


def close_and_read_pads(env, expert) -> np.ndarray:
    """From the grasp moment, run the expert's closing steps and return :func:`finger_pads`."""
    for _ in range(expert.config.close_steps):
        env.step(expert.act())
    return finger_pads(env)


def robot_segmentation_ids(env) -> np.ndarray:
    """Segmentation ids of every robot link (the gripper layer of the hand camera)."""
    from mani_skill.utils.structs import Link

    ids = [i for i, obj in env.unwrapped.segmentation_id_map.items() if isinstance(obj, Link)]
    return np.asarray(sorted(ids), dtype=np.int32)
