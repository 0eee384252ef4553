"""The screw motion the motion-planning solutions plan with (mplib's ``plan_screw``: a straight
line in the TCP's twist, IK per waypoint, time-parameterised with TOPP-RA), re-implemented on
SAPIEN's Pinocchio model so that it needs no mplib."""

from __future__ import annotations


import numpy as np
import sapien
import toppra
import toppra.algorithm
import toppra.constraint
from scipy.spatial.transform import Rotation

from .common import sp as _sp


class _ScrewPlanner:
    """Straight-line (screw) TCP motions on SAPIEN's Pinocchio model of the robot, timed like mplib.

    ``plan_screw`` interpolates the screw from the current TCP pose to the target (waypoints
    every 0.02 of the exponential-coordinate norm, ~2 cm or ~1 deg), solves each waypoint with
    Newton steps on the spatial Jacobian starting from the previous one, checks the joint
    limits, and time-parametrises the joint path like ``mplib.Planner.TOPP`` (toppra, joint
    velocity and acceleration limits, constant-acceleration parametriser) sampled at the control
    time step.  A target the TCP already sits at (< 1e-4 twist) gives a one-waypoint plan.
    """

    def __init__(self, robot, move_group: str, n_arm: int, limit_scale: float):
        self.robot = robot
        self.model = robot._objs[0].create_pinocchio_model()
        self.ee = [link.get_name() for link in robot.get_links()].index(move_group)
        self.n_arm = n_arm
        limits = robot.get_qlimits().cpu().numpy()[0]
        self.lower, self.upper = limits[:, 0], limits[:, 1]
        self.vel_limits = np.ones(n_arm) * limit_scale
        self.acc_limits = np.ones(n_arm) * limit_scale
        self.base_inv = _sp(robot.pose).inv()

    def ee_pose(self, qpos: np.ndarray) -> sapien.Pose:
        """The move-group link's world pose at ``qpos`` (all joints)."""
        self.model.compute_forward_kinematics(qpos)
        return self.base_inv.inv() * self.model.get_link_pose(self.ee)

    @staticmethod
    def _log(T: np.ndarray) -> np.ndarray:
        """Exponential coordinates [v, w] of a rigid transform (the spatial twist T = exp(.)).

        Unlike mplib's ``pose2exp_coordinate`` this keeps rotations under ~0.3 deg (mplib treats
        them as none, which moves the end point by up to ~3 mm at the arm's reach).
        """
        w = Rotation.from_matrix(T[:3, :3]).as_rotvec()
        theta = np.linalg.norm(w)
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        if theta < 1e-6:
            c = 1.0 / 12.0
        else:
            c = (1.0 - theta / 2.0 / np.tan(theta / 2.0)) / theta**2
        v_inv = np.eye(3) - 0.5 * W + c * W @ W
        return np.concatenate([v_inv @ T[:3, 3], w])

    @staticmethod
    def _exp(twist: np.ndarray) -> np.ndarray:
        """The rigid transform exp([v, w]) (closed form)."""
        v, w = twist[:3], twist[3:]
        theta = np.linalg.norm(w)
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        if theta < 1e-9:
            R, V = np.eye(3) + W, np.eye(3) + 0.5 * W
        else:
            a = np.sin(theta) / theta
            b = (1 - np.cos(theta)) / theta**2
            c = (theta - np.sin(theta)) / theta**3
            R = np.eye(3) + a * W + b * W @ W
            V = np.eye(3) + b * W + c * W @ W
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = V @ v
        return T

    def _ik_step(self, qpos: np.ndarray, target: np.ndarray, tol: float = 1e-5, iters: int = 30):
        """Newton steps from ``qpos`` until the TCP (base frame) sits at ``target`` (4x4)."""
        q = qpos.copy()
        for i in range(iters + 1):
            self.model.compute_forward_kinematics(q)
            current = self.model.get_link_pose(self.ee).to_transformation_matrix().astype(np.float64)
            error = self._log(target @ np.linalg.inv(current))
            if np.linalg.norm(error) < tol:
                return q
            if i == iters:
                break
            self.model.compute_full_jacobian(q)
            J = self.model.get_link_jacobian(self.ee, local=False)
            q = q + np.linalg.pinv(J) @ error
        return q if np.linalg.norm(error) < 10 * tol else None

    def plan_screw(self, target: sapien.Pose, qpos: np.ndarray, time_step: float, step: float = 0.02):
        """Joint waypoints (k, n_arm) of a screw motion of the TCP to world pose ``target``, or None.

        Waypoints every ``step`` (norm of the exponential coordinates, ~2 cm or ~1 deg) along
        the screw from the current TCP pose to ``target``, each solved exactly (Newton steps
        on the spatial Jacobian, starting from the previous waypoint), then time-parametrised.
        """
        qpos = np.array(qpos, dtype=np.float64)
        self.model.compute_forward_kinematics(qpos)
        start = self.model.get_link_pose(self.ee).to_transformation_matrix().astype(np.float64)
        goal = (self.base_inv * target).to_transformation_matrix().astype(np.float64)
        twist = self._log(goal @ np.linalg.inv(start))
        path = [qpos[: self.n_arm].copy()]
        n = int(np.ceil(np.linalg.norm(twist) / step))
        if np.linalg.norm(twist) < 1e-4:
            return np.array(path)
        q = qpos
        for k in range(1, n + 1):
            q = self._ik_step(q, self._exp(twist * k / n) @ start)
            if q is None or np.any(q < self.lower - 1e-3) or np.any(q > self.upper + 1e-3):
                return None
            path.append(q[: self.n_arm].copy())
        return self._topp(np.array(path), time_step)

    def _topp(self, path: np.ndarray, time_step: float) -> np.ndarray:
        """mplib's TOPP: time-optimal parametrisation, sampled every ``time_step`` seconds."""
        ss = np.linspace(0, 1, len(path))
        instance = toppra.algorithm.TOPPRA(
            [
                toppra.constraint.JointVelocityConstraint(self.vel_limits),
                toppra.constraint.JointAccelerationConstraint(self.acc_limits),
            ],
            toppra.SplineInterpolator(ss, path),
            parametrizer="ParametrizeConstAccel",
        )
        trajectory = instance.compute_trajectory()
        if trajectory is None:
            return path
        samples = np.linspace(0, trajectory.duration, int(trajectory.duration / time_step))
        if len(samples) == 0:
            return path[-1:]
        return np.asarray(trajectory(samples))
