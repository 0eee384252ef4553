"""A scripted pick-and-place expert that can execute a perturbed grasp.

The expert reads the task's reference grasp and placement waypoints, turns them into a TCP path
(pre-grasp, descend, close, lift, transport, release, retreat) and converts the path into
``pd_joint_pos`` targets with batched pytorch-kinematics IK. With a :class:`GraspNoise`, the
*executed* grasp is the intended one composed with a random offset, while every later waypoint is
still planned from the *intended* grasp, as a policy that does not know it grasped badly would:
the grasp error is carried into the placement.

A grasp's whole plan is computed before it starts (the scene is known and static until the
grasp): at :meth:`ScriptedExpert.reset` for the first, and in :meth:`ScriptedExpert.act` once the
previous grasp's plan has run out for a task of several grasps; every other step is a table
lookup.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from mani_skill.utils.structs.pose import Pose

from ms_graspcorrect.kinematics import PandaIK
from ms_graspcorrect.motion import plan_joint_path
from ms_graspcorrect.tasks.stock import grasp_spec

from .grasp_noise import GraspNoise

OPEN, CLOSED = 1.0, -1.0


@dataclass(frozen=True)
class ExpertConfig:
    """Timing and geometry of the expert's motions.

    Attributes:
        pregrasp_height: back-off (m) along the approach axis before descending to the grasp.
        lift_height: how far (m) the grasped object is lifted before transport.
        step_length: TCP travel (m) per control step on free moves.
        descend_steps: control steps of the final descent; the hook's pre-grasp frame
            (W = 10 steps before the grasp) falls inside it.
        close_steps, release_steps, settle_steps: control steps holding still.
        ik_spacing: TCP distance (m) between IK key points; joints are interpolated between.
    """

    pregrasp_height: float = 0.10
    lift_height: float = 0.12
    step_length: float = 0.012
    descend_steps: int = 16
    close_steps: int = 8
    release_steps: int = 6
    settle_steps: int = 4
    ik_spacing: float = 0.02

    def __post_init__(self):
        # The pre-grasp frame (W = 10 steps before the grasp) must fall inside the descent.
        if not self.settle_steps < 10 < self.descend_steps + self.settle_steps:
            raise ValueError("need settle_steps < 10 < descend_steps + settle_steps so that the pre-grasp frame "
                             f"(W=10) falls in the descent; got descend_steps={self.descend_steps}, "
                             f"settle_steps={self.settle_steps}")
        for name in ("pregrasp_height", "lift_height", "step_length", "ik_spacing"):
            if getattr(self, name) <= 0:
                raise ValueError(f"ExpertConfig.{name} must be > 0; got {getattr(self, name)}")


@dataclass
class EpisodeResult:
    """What one expert episode did. Tensors are per env (B,)."""

    seed: int
    success: np.ndarray
    steps: int
    seconds: float
    grasp_step: int
    ik_failed: np.ndarray
    noise_offset: np.ndarray  # (B, 3) executed-grasp translation in the TCP frame (m)
    noise_quat: np.ndarray  # (B, 4) executed-grasp rotation in the TCP frame (wxyz)
    info: dict = field(default_factory=dict)


class ScriptedExpert:
    """Pick-and-place expert for this package's tasks and the supported stock ManiSkill tasks.

    Args:
        env: a ManiSkill env (wrapped or not) made with ``control_mode="pd_joint_pos"``.
        noise: grasp perturbation; ``None`` or :meth:`GraspNoise.none` for the clean expert.
        noise_seed: mixed with each episode's seed, so noise is reproducible per episode and
            independent of the placement randomness.
        config: motion timing.
        aware: plan the lift and placement from the *executed* grasp (an expert that sees how it
            grasped: its demonstrations vary the in-hand pose and still place the object right).
            Default ``False``: from the intended grasp, as a policy that does not know it grasped
            badly.
    """

    def __init__(self, env, noise: GraspNoise | None = None, noise_seed: int = 0, config: ExpertConfig | None = None,
                 aware: bool = False):
        self.env = env.unwrapped
        if self.env.control_mode != "pd_joint_pos":
            raise ValueError(
                f"ScriptedExpert drives the arm with joint targets; make the env with "
                f"control_mode='pd_joint_pos' (got {self.env.control_mode!r})"
            )
        self.spec = grasp_spec(self.env)
        self.noise = noise or GraspNoise.none()
        self.noise_seed = int(noise_seed)
        self.config = config or ExpertConfig()
        self.aware = bool(aware)
        self.ik = PandaIK(device=self.env.device)
        self._plan: torch.Tensor | None = None
        self._t = 0
        self.num_grasps, self.grasp_index = 1, 0

    # ------------------------------------------------------------------ planning
    def reset(self, episode_seed: int) -> None:
        """Plan the episode just reset with ``episode_seed`` (call right after ``env.reset``).

        A task that needs several grasps (``grasps_needed``, e.g. PlaceCups-v2's 2 or 3 mugs) is
        planned one grasp at a time: when a grasp's plan has run out, :meth:`act` plans the next
        from where the scene is then, with noise drawn for that grasp.
        """
        self._episode_seed = int(episode_seed)
        needed = getattr(self.env, "grasps_needed", None)
        # With num_envs > 1 every env makes the most grasps any env needs (an env done early
        # repeats its plan's last target); the evaluations here run one env at a time.
        self.num_grasps = max(int(needed.max()), 1) if needed is not None else 1
        self.grasp_index = 0
        self.ik_failed_any = np.zeros(self.env.num_envs, dtype=bool)
        #: the control step at which each segment of the episode ends, every grasp's in order
        #: (what a keyframe policy learns from; :mod:`.demos` stores it with each trajectory)
        self.episode_segment_ends: list[int] = []
        self._grasp_start = 0
        self._plan_grasp()

    def _plan_grasp(self) -> None:
        """Plan grasp ``self.grasp_index`` from the present scene (the first keeps the single-grasp
        noise stream, so single-grasp episodes draw what they always drew)."""
        b = self.env.num_envs
        key = [self.noise_seed, self._episode_seed] + ([self.grasp_index] if self.grasp_index else [])
        offset, quat = self.noise.sample(np.random.default_rng(key), b)
        self.noise_offset, self.noise_quat = offset.numpy(), quat.numpy()
        intended = self.spec.reference_grasp()
        noise = Pose.create_from_pq(p=offset.to(intended.device), q=quat.to(intended.device))
        (self._plan, self.ik_failed, ends), segments = self._plan_from(intended, noise)
        if self.ik_failed.any():
            # A parallel-jaw grasp is the same grasp turned by pi about the approach axis; the
            # other wrist turn is often reachable where the first is not (joint limits).
            flip = Pose.create_from_pq(p=torch.zeros(1, 3), q=torch.tensor([[0.0, 0.0, 0.0, 1.0]])).to(intended.device)
            failed = torch.as_tensor(self.ik_failed, device=intended.device)[:, None]
            retry = Pose.create(torch.where(failed, (intended * flip).raw_pose, intended.raw_pose))
            (plan, ik_failed, retry_ends), retry_segments = self._plan_from(retry, noise)
            if ik_failed.sum() < self.ik_failed.sum():
                self._plan, self.ik_failed, ends, segments = plan, ik_failed, retry_ends, retry_segments
        self.ik_failed_any |= self.ik_failed
        self.grasp_step = ends[2]  # first control step of this grasp's plan with the gripper closing
        #: the plan's keyframes: (TCP pose in the world, steps or None, gripper) per segment, and
        #: the control step at which each segment ends (what a keyframe policy learns from)
        self.segments, self.segment_ends = segments, ends
        self.episode_segment_ends += [self._grasp_start + int(e) for e in ends]
        self._t = 0

    def _plan_from(self, intended: Pose, noise: Pose):
        """Segments of the episode for an intended grasp and the noise composed onto it."""
        executed = intended * noise
        believed = executed if self.aware else intended  # the grasp as the policy believes it is
        obj = self.spec.target_actor_pose
        obj_to_tcp = obj.inv() * believed
        c = self.config
        up = lambda pose, h: Pose.create_from_pq(  # noqa: E731 - world-z lift of a pose
            p=pose.p + torch.tensor([0.0, 0.0, h], device=pose.p.device), q=pose.q)
        back_off = Pose.create_from_pq(p=torch.tensor([[0.0, 0.0, -c.pregrasp_height]]))
        # (target pose, steps or None for distance-based, gripper) per segment.
        opening = float(getattr(self.spec, "grasp_opening", OPEN))
        segments = [
            (executed * back_off.to(executed.device), None, opening),
            (executed, c.descend_steps, opening),
            (executed, c.settle_steps, opening),
            (executed, c.close_steps, CLOSED),
            (up(believed, c.lift_height), None, CLOSED),
        ]
        for wp in self.spec.placement_waypoints():
            segments.append((wp * obj_to_tcp, None, CLOSED))
        release = segments[-1][0]
        if getattr(self.spec, "release", True):
            segments += [
                (release, c.settle_steps, CLOSED),
                (release, c.release_steps, OPEN),
                (up(release, c.pregrasp_height), None, OPEN),
                (up(release, c.pregrasp_height), c.settle_steps + int(getattr(self.spec, "REST_STEPS", 0)), OPEN),
            ]
        else:  # hold the object still at the last waypoint
            segments.append((release, c.settle_steps * 3, CLOSED))
        return self._joint_plan(segments), segments

    def _joint_plan(self, segments) -> tuple[torch.Tensor, np.ndarray, list[int]]:
        """(T, B, 8) joint/gripper targets, per-env IK failure, and the step each segment ends."""
        plan = plan_joint_path(self.env.agent, self.ik, segments, self.config.step_length, self.config.ik_spacing)
        return plan.targets.to(self.env.device), plan.ik_failed.cpu().numpy(), plan.segment_ends

    # ------------------------------------------------------------------ acting
    @property
    def horizon(self) -> int:
        """Control steps of the present grasp's plan."""
        if self._plan is None:
            raise RuntimeError("call reset(episode_seed) after env.reset before acting")
        return self._plan.shape[0]

    @property
    def finished(self) -> bool:
        """Every grasp's plan has run out."""
        return self.grasp_index == self.num_grasps - 1 and self._t >= self.horizon

    def act(self, obs=None) -> torch.Tensor:
        """The next (B, 8) action: 7 joint targets and the gripper command (+1 open, -1 closed)."""
        if self._t >= self.horizon and self.grasp_index < self.num_grasps - 1:
            self.grasp_index += 1
            self._grasp_start += self.horizon
            self._plan_grasp()
        t = min(self._t, self.horizon - 1)
        self._t += 1
        return self._plan[t]

    def run_episode(self, seed: int, env=None, options: dict | None = None) -> EpisodeResult:
        """Reset ``env`` (default: the one given at construction) with ``seed`` (and the reset's
        ``options``, e.g. ``{"reconfigure": True}`` for a rebuilt scene) and run the plan."""
        env = env if env is not None else self.env
        start = time.perf_counter()
        env.reset(seed=seed, options=options)
        self.reset(seed)
        info, steps = {}, 0
        first = (self.grasp_step, self.noise_offset, self.noise_quat)
        while not self.finished:
            _, _, _, _, info = env.step(self.act())
            steps += 1
        success = info["success"].cpu().numpy().astype(bool)
        return EpisodeResult(
            seed=seed, success=success, steps=steps, seconds=time.perf_counter() - start,
            grasp_step=first[0], ik_failed=self.ik_failed_any, noise_offset=first[1], noise_quat=first[2],
            info={k: v.cpu().numpy() for k, v in info.items() if torch.is_tensor(v)},
        )


