"""Action generation routes: from the stages' outputs to the corrected TCP pose.

- :class:`GeometricRoute`: straight from the detected 3D contacts (the goal TCP of
  :func:`ms_graspcorrect.goal.goal_tcp_pose`); needs no weights.
- :class:`GCBCRoute`: the paper's goal-conditioned diffusion policy on (o_t(g), o*_t(g), a_t(g)),
  from a local checkpoint (:mod:`ms_graspcorrect.training`).
- :class:`OracleRoute`: the task's reference stable grasp, for the evaluation's upper bound.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ms_graspcorrect.goal import GoalImage, goal_tcp_pose


@dataclass
class CorrectionContext:
    """What the stages produced for one env at its grasp moment (world frame unless noted)."""

    env: object
    b: int
    frame: object  # CameraFrame at t(g), env b only
    pre_frame: object  # CameraFrame at t(g)-W, env b only
    tcp_world: np.ndarray  # (4, 4) at t(g)
    action: np.ndarray  # (8,) the grasp action [p, q wxyz, gripper] in the robot-base frame
    contacts: np.ndarray | None = None  # (2, 3)
    goal: GoalImage | None = None
    extra: dict = field(default_factory=dict)


class ActionRoute(Protocol):
    """What a route says of itself: ``needs_goal_image`` (the goal is composed for it);
    ``reference`` (its grasp is the task's own, executed as it is: no detection, no gate, no second
    look; the evaluation's oracle); ``learned`` (a learned action, which ``gcbc_override_mm`` may
    put before a grasp the gate keeps). A route that leaves the last two out is neither."""

    name: str
    needs_goal_image: bool
    reference: bool
    learned: bool

    def corrected_pose(self, ctx: CorrectionContext) -> np.ndarray:
        """(4, 4) corrected TCP pose in the world; raise ``ValueError`` when there is none."""


class GeometricRoute:
    """The TCP whose pads sit on the detected contacts, keeping t(g)'s approach axis.

    ``depth="contacts"`` (default) puts the pads at the contacts' depth (the detector's: 12 mm
    below the object's top). ``depth="policy"`` keeps the policy's depth along the approach axis
    when it is within ``depth_tolerance`` of the contacts' (the idea: the top-down view says where
    on the contour to grip, the policy's demonstrations how deep); it measured worse for the noisy
    expert and for two of three learned policies (docs/history/results_rounds_1-8.md).
    """

    name = "geometric"
    needs_goal_image, reference, learned = False, False, False

    def __init__(self, contact_offset=(0.0, 0.0, 0.0005), depth: str = "contacts", depth_tolerance: float = 0.01):
        if depth not in ("policy", "contacts"):
            raise ValueError(f"depth must be 'policy' or 'contacts'; got {depth!r}")
        self.contact_offset, self.depth, self.depth_tolerance = contact_offset, depth, depth_tolerance

    def corrected_pose(self, ctx: CorrectionContext) -> np.ndarray:
        if ctx.contacts is None:
            raise ValueError("the geometric route needs the detected contacts")
        pose = goal_tcp_pose(np.asarray(ctx.contacts, dtype=np.float64), ctx.tcp_world, self.contact_offset)
        if self.depth == "policy":
            z = pose[:3, 2]
            dz = float((ctx.tcp_world[:3, 3] - pose[:3, 3]) @ z)
            if abs(dz) <= self.depth_tolerance:
                pose[:3, 3] += dz * z
        return pose


class OracleRoute:
    """The stable grasp the task defines (``reference_grasp()``), nearest of its two symmetric turns."""

    name = "oracle"
    needs_goal_image, reference, learned = False, True, False

    def corrected_pose(self, ctx: CorrectionContext) -> np.ndarray:
        from ms_graspcorrect.tasks.stock import grasp_spec

        ref = grasp_spec(ctx.env.unwrapped).reference_grasp().to_transformation_matrix()[ctx.b].cpu().numpy()
        ref = ref.astype(np.float64)
        if ref[:3, 1] @ ctx.tcp_world[:3, 1] < 0:  # the jaws are symmetric: the smaller turn
            ref[:3, :2] *= -1
        return ref


class GCBCRoute:
    """The GCBC diffusion policy from a local checkpoint: a^o = pi(o_t(g), o*_t(g), a_t(g))."""

    name = "gcbc"
    needs_goal_image, reference, learned = True, False, True

    def __init__(self, checkpoint, device: str = "cpu", seed: int = 0):
        from ms_graspcorrect.gcbc.policy import GCBCPolicy

        self.policy = GCBCPolicy.load(checkpoint, device=device)
        self.seed = seed

    def corrected_pose(self, ctx: CorrectionContext) -> np.ndarray:
        if ctx.goal is None or not ctx.goal.ok:
            raise ValueError("the GCBC route needs a goal image")
        a_o = self.policy.correct(ctx.frame.rgb[0], ctx.goal.rgb, ctx.action, seed=self.seed)
        base = ctx.env.unwrapped.agent.robot.pose.to_transformation_matrix()[ctx.b].cpu().numpy().astype(np.float64)
        return base @ pose_matrix(a_o[:3], a_o[3:7])


def pose_matrix(p, q_wxyz) -> np.ndarray:
    """(4, 4) pose from a position and a wxyz quaternion."""
    import torch

    from ms_graspcorrect.kinematics import quat_to_matrix

    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(torch.as_tensor(np.asarray(q_wxyz, dtype=np.float64))[None])[0].numpy()
    m[:3, 3] = p
    return m


def is_reference(route) -> bool:
    """Whether ``route`` executes the task's own grasp (:class:`ActionRoute`; ``False`` when unsaid)."""
    return bool(getattr(route, "reference", False))


def is_learned(route) -> bool:
    """Whether ``route``'s action is learned (:class:`ActionRoute`; ``False`` when unsaid)."""
    return bool(getattr(route, "learned", False))


def make_route(name: str, checkpoint=None, depth: str = "contacts") -> ActionRoute:
    if name == "geometric":
        return GeometricRoute(depth=depth)
    if name == "oracle":
        return OracleRoute()
    if name == "gcbc":
        if checkpoint is None:  # the shipped one (docs/gcbc.md)
            from ms_graspcorrect.weights import default_gcbc_checkpoint

            checkpoint = default_gcbc_checkpoint()
        return GCBCRoute(checkpoint)
    raise ValueError(f"unknown action route {name!r}; choose geometric, gcbc or oracle")
