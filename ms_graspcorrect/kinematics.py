"""Batched inverse kinematics for the Panda arm on pytorch-kinematics.

The experts in ``baselines/`` and the correction hook both turn end-effector (``panda_hand_tcp``)
poses into arm joint targets with this solver. It is batched over environments and runs on
whatever device the simulation tensors live on, so the same code serves CPU and GPU simulation.

Poses are ``(p, q)`` pairs in the robot's base frame: ``p`` (B, 3) metres and ``q`` (B, 4)
quaternions in SAPIEN's (w, x, y, z) order.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass
from pathlib import Path

import pytorch_kinematics as pk
import torch

PANDA_ARM_DOF = 7
TCP_LINK = "panda_hand_tcp"


def panda_urdf_path() -> Path:
    """The Panda URDF that ManiSkill's ``panda``/``panda_wristcam`` agents load."""
    from mani_skill import PACKAGE_ASSET_DIR

    return Path(PACKAGE_ASSET_DIR) / "robots" / "panda" / "panda_v2.urdf"


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(B, 4) wxyz quaternions -> (B, 3, 3) rotation matrices."""
    q = q / q.norm(dim=-1, keepdim=True)
    return pk.quaternion_to_matrix(q)


def matrix_to_quat(r: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) rotation matrices -> (B, 4) unit wxyz quaternions."""
    q = pk.matrix_to_quaternion(r)
    return q / q.norm(dim=-1, keepdim=True)


def rotation_error(r_target: torch.Tensor, r_current: torch.Tensor) -> torch.Tensor:
    """Axis-angle vector (B, 3) that rotates ``r_current`` onto ``r_target`` (world frame)."""
    r_err = r_target @ r_current.transpose(-1, -2)
    return pk.matrix_to_axis_angle(r_err)


@dataclass
class IKResult:
    """Outcome of one batched IK solve.

    Attributes:
        qpos: (B, 7) arm joint positions.
        pos_error: (B,) remaining position error in metres.
        rot_error: (B,) remaining rotation error in radians.
        converged: (B,) bool, both errors under the solver's tolerances.
    """

    qpos: torch.Tensor
    pos_error: torch.Tensor
    rot_error: torch.Tensor
    converged: torch.Tensor


class PandaIK:
    """Damped least-squares IK for the Panda's ``panda_hand_tcp``, batched over environments.

    Args:
        device: torch device of the inputs and outputs.
        max_iterations: iterations per solve; warm-started solves along a path need only a few.
        damping: Levenberg-Marquardt damping (squared), trades speed for stability near
            singularities.
        pos_tolerance: metres under which a solve counts as converged.
        rot_tolerance: radians under which a solve counts as converged.
    """

    def __init__(
        self,
        device: str | torch.device = "cpu",
        max_iterations: int = 30,
        damping: float = 1e-4,
        pos_tolerance: float = 1e-4,
        rot_tolerance: float = 1e-3,
    ):
        if max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
        self.device = torch.device(device)
        self.max_iterations = max_iterations
        self.damping = damping
        self.pos_tolerance = pos_tolerance
        self.rot_tolerance = rot_tolerance
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            # urdf_parser_py prints a line for every Gazebo-only tag in ManiSkill's URDF.
            chain = pk.build_serial_chain_from_urdf(
                panda_urdf_path().read_bytes(), end_link_name=TCP_LINK, root_link_name="panda_link0"
            )
        self.chain = chain.to(dtype=torch.float32, device=self.device)
        limits = torch.tensor(self.chain.get_joint_limits(), dtype=torch.float32, device=self.device)
        self.lower, self.upper = limits[0], limits[1]
        # Links moved by each actuated joint, with the joint axis in that link's frame: the
        # geometric Jacobian from one all-links forward pass is ~3x faster than chain.jacobian.
        names = self.chain.get_joint_parameter_names()
        frames = [f for f in self.chain.get_frame_names(exclude_fixed=True)]
        self._joint_links = [f for f in frames if self.chain.find_frame(f).joint.name in names]
        self._axes = torch.stack([
            self.chain.find_frame(f).joint.axis.to(self.device, torch.float32) for f in self._joint_links
        ])  # (7, 3)

    def forward(self, qpos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Forward kinematics: (B, 7) joints -> TCP position (B, 3) and rotation (B, 3, 3)."""
        m = self.chain.forward_kinematics(qpos.to(self.device, torch.float32)).get_matrix()
        return m[:, :3, 3], m[:, :3, :3]

    def jacobian(self, qpos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Geometric Jacobian (B, 6, 7) of the TCP (linear; angular, world frame) and its (B, 4, 4) pose."""
        fk = self.chain.forward_kinematics(qpos, end_only=False)
        ee = fk[TCP_LINK].get_matrix()  # (B, 4, 4)
        mats = torch.stack([fk[name].get_matrix() for name in self._joint_links], 1)  # (B, 7, 4, 4)
        axes = (mats[..., :3, :3] @ self._axes.unsqueeze(-1)).squeeze(-1)  # (B, 7, 3)
        lin = torch.cross(axes, ee[:, None, :3, 3] - mats[..., :3, 3], dim=-1)
        return torch.cat([lin, axes], -1).transpose(1, 2), ee

    def solve(self, p: torch.Tensor, q: torch.Tensor, q_init: torch.Tensor) -> IKResult:
        """Joint positions that put the TCP at ``(p, q)`` (base frame), starting from ``q_init``.

        Args:
            p: (B, 3) target positions.
            q: (B, 4) target wxyz quaternions.
            q_init: (B, 7) starting joint positions (the current or previous solution).
        """
        p = p.to(self.device, torch.float32)
        r_target = quat_to_matrix(q.to(self.device, torch.float32))
        th = q_init.to(self.device, torch.float32).clone()
        eye = torch.eye(6, device=self.device)
        for _ in range(self.max_iterations):
            jac, m = self.jacobian(th)  # (B, 6, 7), (B, 4, 4)
            err = torch.cat([p - m[:, :3, 3], rotation_error(r_target, m[:, :3, :3])], dim=-1)
            pos_err = err[:, :3].norm(dim=-1)
            rot_err = err[:, 3:].norm(dim=-1)
            if bool(((pos_err < self.pos_tolerance) & (rot_err < self.rot_tolerance)).all()):
                break  # the errors of th are measured: no second forward pass (the same pose, bit for bit)
            jjt = jac @ jac.transpose(-1, -2) + self.damping * eye  # (B, 6, 6)
            dq = (jac.transpose(-1, -2) @ torch.linalg.solve(jjt, err.unsqueeze(-1))).squeeze(-1)
            th = torch.clamp(th + dq, self.lower, self.upper)
        else:
            pos, rot = self.forward(th)
            pos_err = (p - pos).norm(dim=-1)
            rot_err = rotation_error(r_target, rot).norm(dim=-1)
        converged = (pos_err < 10 * self.pos_tolerance) & (rot_err < 10 * self.rot_tolerance)
        return IKResult(qpos=th, pos_error=pos_err, rot_error=rot_err, converged=converged)
