"""Shared machinery of this package's grasp-critical Panda tasks.

Every task is a pick-and-place whose success depends on *where* the object was grasped: the
object must end up in a tight fit (a block squarely on a block, a ring around a spoke, a shape
through its hole, a cup inside a cup or a holder's socket), so a grasp that is off by a couple of
centimetres carries that error all the way to the place pose.

Besides ManiSkill's hooks each task exposes the grasp interface the experts and the correction
hook use, all batched over ``num_envs``:

- ``target_actor_pose`` / ``target_segmentation_id``: the object to grasp,
- ``task_description``: one RLBench-style instruction per env,
- ``reference_grasp()``: a stable top-down TCP pose for the target,
- ``placement_waypoints()``: the target object's poses after the grasp; the last is the release.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import pytorch_kinematics as pk
import sapien
import torch

from mani_skill.agents.robots import Panda
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.scene_builder.table import TableSceneBuilder
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.pose import Pose

# Panda joints with the hand pulled back over the table's near edge (TCP at world (-0.25, 0, 0.32),
# pointing down), so the arm does not hide the objects from the top camera at reset.
REST_QPOS = (0.0, -0.563, 0.0, -2.6396, 0.0, 2.0765, 0.7854, 0.04, 0.04)
MAX_SEED = 2**32 - 1


def yaw_quat(yaw: torch.Tensor) -> torch.Tensor:
    """(B,) yaw angles about world z -> (B, 4) wxyz quaternions."""
    z = torch.zeros_like(yaw)
    return torch.stack([torch.cos(yaw / 2), z, z, torch.sin(yaw / 2)], dim=-1)


def quat_yaw(q: torch.Tensor) -> torch.Tensor:
    """Yaw about world z of (B, 4) wxyz quaternions (exact for z-only rotations)."""
    w, x, y, z = q.unbind(-1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def wrap_angle(a: torch.Tensor, period: float = 2 * math.pi) -> torch.Tensor:
    """Wrap to (-period/2, period/2]."""
    return a - period * torch.round(a / period)


def rotate_z(v: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Rotate (B, 3) vectors by (B,) yaw angles about world z."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    return torch.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], -1)


def nearest_symmetric_yaw(yaw: torch.Tensor, period, reference) -> torch.Tensor:
    """The angle among ``yaw + k * period`` closest to ``reference`` (an object's symmetric faces).

    ``period`` may be a float or a (B,) tensor; a period of 0 means every yaw is equivalent
    (a cylinder), so the answer is the reference itself.
    """
    period = torch.as_tensor(period, dtype=yaw.dtype, device=yaw.device).expand_as(yaw)
    reference = torch.as_tensor(reference, dtype=yaw.dtype, device=yaw.device).expand_as(yaw)
    safe = torch.where(period > 0, period, torch.ones_like(period))
    return torch.where(period > 0, reference + wrap_angle(yaw - reference, safe), reference)


def top_down_grasp(center: torch.Tensor, closing_yaw: torch.Tensor) -> Pose:
    """TCP pose approaching straight down with the fingers closing along ``closing_yaw``.

    The closing direction is flipped by pi where needed so that the hand stays within +-90 deg
    of the Panda's home orientation (TCP y = -world y), which keeps joint 7 far from its limits.

    Args:
        center: (B, 3) point between the finger pads.
        closing_yaw: (B,) world yaw of the closing (TCP y) axis.
    """
    yaw = wrap_angle(closing_yaw - (-math.pi / 2), math.pi) + (-math.pi / 2)
    c, s = torch.cos(yaw), torch.sin(yaw)
    zero = torch.zeros_like(c)
    y_axis = torch.stack([c, s, zero], -1)
    z_axis = torch.stack([zero, zero, -torch.ones_like(c)], -1)
    x_axis = torch.cross(y_axis, z_axis, dim=-1)
    rot = torch.stack([x_axis, y_axis, z_axis], dim=-1)  # columns, (B, 3, 3)
    return Pose.create_from_pq(p=center, q=pk.matrix_to_quaternion(rot))


def sample_separated_xy(b: int, n: int, low, high, min_dist: float, max_trials: int = 500) -> torch.Tensor:
    """(b, n, 2) points uniform in the box ``low..high`` with pairwise distance >= ``min_dist``.

    Rejection-samples each point against those already placed, batched over envs; raises when a
    layout cannot be found, rather than silently overlapping objects.
    """
    low_t, high_t = torch.tensor(low, dtype=torch.float32), torch.tensor(high, dtype=torch.float32)
    out = torch.zeros(b, n, 2)
    for i in range(n):
        todo = torch.ones(b, dtype=torch.bool)
        for _ in range(max_trials):
            cand = low_t + torch.rand(b, 2) * (high_t - low_t)
            ok = todo.clone()
            if i:
                ok &= (torch.linalg.norm(out[:, :i] - cand[:, None], dim=-1) >= min_dist).all(-1)
            out[ok, i] = cand[ok]
            todo &= ~ok
            if not todo.any():
                break
        else:
            raise RuntimeError(f"could not place {n} objects {min_dist} m apart in {low}..{high}")
    return out


def place_fixture(actor: Actor, b: int, x_range, y_range, max_yaw_deg: float) -> torch.Tensor:
    """Put a fixture on a random side (y > 0 or y < 0) of the workspace; return that side (B,) +-1.

    The fixture's centre is uniform in ``x_range`` and ``|y|`` in ``y_range`` on the chosen side,
    its yaw uniform in +-``max_yaw_deg``; the task's loose objects go on the other side.
    """
    side = torch.where(torch.rand(b) < 0.5, -1.0, 1.0)
    x = x_range[0] + torch.rand(b) * (x_range[1] - x_range[0])
    y = side * (y_range[0] + torch.rand(b) * (y_range[1] - y_range[0]))
    yaw = (torch.rand(b) - 0.5) * math.radians(2 * max_yaw_deg)
    actor.set_pose(Pose.create_from_pq(p=torch.stack([x, y, torch.zeros(b)], -1), q=yaw_quat(yaw)))
    return side


def gather_pose(actors: Sequence[Actor], index: torch.Tensor) -> Pose:
    """Per-env pose of ``actors[index[b]]``."""
    raw = torch.stack([a.pose.raw_pose for a in actors], dim=0)  # (K, B, 7)
    b = torch.arange(raw.shape[1], device=raw.device)
    return Pose.create(raw[index.to(raw.device), b])


class GraspTaskEnv(BaseEnv):
    """Base class: table scene, cameras, seeds/options validation and the grasp interface.

    Subclasses set ``VARIATIONS`` and ``DESCRIPTIONS`` and implement ``_build_objects``,
    ``_place_objects``, ``_target_actors``, ``reference_grasp``, ``placement_waypoints`` and
    ``_is_placed``.
    """

    SUPPORTED_ROBOTS = ["panda_wristcam", "panda"]
    SUPPORTED_REWARD_MODES = ["normalized_dense", "dense", "sparse", "none"]  # first = default
    agent: Panda

    #: Names of the task's variations (a colour, a shape); ``reset(options={"variation": name})``.
    VARIATIONS: ClassVar[tuple[str, ...]] = ()
    #: RLBench-style instruction templates, formatted with ``variation=...`` and task fields.
    DESCRIPTIONS: ClassVar[tuple[str, ...]] = ()
    #: Control steps a policy should wait after a release for the placed object to come to rest
    #: (a mug swinging on a spoke is not static yet).
    REST_STEPS: ClassVar[int] = 0
    #: The most pick-and-place grasps an episode needs (a task of several says ``grasps_needed``).
    MAX_GRASPS: ClassVar[int] = 1
    RESET_OPTIONS: ClassVar[frozenset[str]] = frozenset({"env_idx", "reconfigure", "variation"})

    def __init__(self, *args, robot_uids="panda_wristcam", robot_init_qpos_noise=0.02, camera_size=128, **kwargs):
        base_params = set(inspect.signature(BaseEnv.__init__).parameters) - {"self", "args", "kwargs"}
        unknown = sorted(set(kwargs) - base_params)
        if unknown:
            valid = sorted(base_params | {"robot_uids", "robot_init_qpos_noise", "camera_size"})
            raise TypeError(f"Unknown option(s) {unknown} for {type(self).__name__}. Valid options: {valid}.")
        if robot_uids not in self.SUPPORTED_ROBOTS:
            raise ValueError(f"robot_uids must be one of {self.SUPPORTED_ROBOTS}; got {robot_uids!r}")
        if not (0.0 <= float(robot_init_qpos_noise) <= 0.2):
            raise ValueError(f"robot_init_qpos_noise must be in [0, 0.2] rad; got {robot_init_qpos_noise}")
        if int(camera_size) < 32 or int(camera_size) > 1024:
            raise ValueError(f"camera_size must be in [32, 1024] pixels; got {camera_size}")
        self.robot_init_qpos_noise = float(robot_init_qpos_noise)
        self.camera_size = int(camera_size)
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    # ------------------------------------------------------------------ ManiSkill hooks
    @property
    def _default_sensor_configs(self):
        # Straight down over the workspace; image up = world +x (away from the robot).
        pose = sapien_utils.look_at(eye=[0.02, 0.0, 0.75], target=[0.02, 0.0, 0.0], up=[1.0, 0.0, 0.0])
        size = self.camera_size
        return [CameraConfig("top_camera", pose, size, size, math.radians(50), 0.01, 10)]

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at([0.55, 0.55, 0.55], [0.0, 0.0, 0.08])
        return CameraConfig("render_camera", pose, 512, 512, 1.0, 0.01, 10)

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=[-0.615, 0, 0]))

    def _load_scene(self, options: dict):
        self.table_scene = TableSceneBuilder(env=self, robot_init_qpos_noise=self.robot_init_qpos_noise)
        self.table_scene.build()
        self._build_objects()

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            b = len(env_idx)
            self.table_scene.initialize(env_idx)
            qpos = torch.tensor(REST_QPOS).expand(b, -1).clone()
            qpos[:, :7] += torch.randn(b, 7) * self.robot_init_qpos_noise
            self.agent.reset(qpos)
            if not hasattr(self, "variation_index"):
                self.variation_index = torch.zeros(self.num_envs, dtype=torch.long)
                self.description_index = torch.zeros(self.num_envs, dtype=torch.long)
            variation = options.get("variation")
            if variation is None:
                self.variation_index[env_idx] = torch.randint(len(self.VARIATIONS), (b,))
            elif isinstance(variation, str):
                self.variation_index[env_idx] = self._variation_ids(variation, b)
            else:  # one name per env (validated against num_envs in reset): those being reset
                self.variation_index[env_idx] = self._variation_ids(variation, self.num_envs)[env_idx]
            self.description_index[env_idx] = torch.randint(len(self.DESCRIPTIONS), (b,))
            self._place_objects(env_idx, options)

    def reset(self, seed=None, options=None):
        self._check_seed(seed)
        options = {} if options is None else dict(options)
        unknown = sorted(set(options) - self.RESET_OPTIONS)
        if unknown:
            raise ValueError(
                f"Unknown reset option(s) {unknown} for {type(self).__name__}. "
                f"Valid options: {sorted(self.RESET_OPTIONS)}."
            )
        if options.get("variation") is not None:
            self._variation_ids(options["variation"], self.num_envs)  # validate before resetting
        return super().reset(seed=seed, options=options)

    def _check_seed(self, seed):
        if seed is None:
            return
        seeds = list(seed) if isinstance(seed, (list, tuple, np.ndarray)) else [seed]
        for s in seeds:
            if isinstance(s, (bool, np.bool_)) or not isinstance(s, (int, np.integer)):
                raise TypeError(f"seed must be an int in [0, {MAX_SEED}] or a list of them; got {s!r}")
            if not 0 <= int(s) <= MAX_SEED:
                raise ValueError(f"seed must be in [0, {MAX_SEED}]; got {int(s)}")
        if len(seeds) > 1 and len(seeds) != self.num_envs:
            raise ValueError(f"a list of seeds needs one per env ({self.num_envs}); got {len(seeds)}")

    def _variation_ids(self, variation, b: int) -> torch.Tensor:
        names = [variation] * b if isinstance(variation, str) else list(variation)
        if len(names) != b:
            raise ValueError(f"options['variation'] needs one name or {b} names; got {len(names)}")
        bad = [n for n in names if n not in self.VARIATIONS]
        if bad:
            raise ValueError(
                f"Unknown variation {bad[0]!r} for {type(self).__name__}. Valid: {list(self.VARIATIONS)}."
            )
        return torch.tensor([self.VARIATIONS.index(n) for n in names], device=self.device)

    # ------------------------------------------------------------------ grasp interface
    def _target_actors(self) -> tuple[Sequence[Actor], torch.Tensor]:
        """Candidate grasp targets and, per env, the index of the one to grasp."""
        raise NotImplementedError

    @property
    def target_actor_pose(self) -> Pose:
        actors, idx = self._target_actors()
        return actors[0].pose if len(actors) == 1 else gather_pose(actors, idx)

    @property
    def target_segmentation_id(self) -> torch.Tensor:
        """(B,) segmentation id of the grasp target in the cameras' ``segmentation`` images."""
        actors, idx = self._target_actors()
        ids = torch.stack([a.per_scene_id.to(self.device) for a in actors], 0)  # (K, B)
        return ids[idx, torch.arange(self.num_envs, device=self.device)]

    def is_target_grasped(self) -> torch.Tensor:
        actors, idx = self._target_actors()
        grasped = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        # Contact queries are the costliest part of a CPU step: ask only about actual targets.
        for k in torch.unique(idx).tolist():
            mask = idx == k
            grasped[mask] = self.agent.is_grasping(actors[k])[mask]
        return grasped

    def any_grasped(self, actors: Sequence[Actor]) -> torch.Tensor:
        """(B,) the gripper holds any of ``actors`` (a task of several grasps: not only the target)."""
        return torch.stack([self.agent.is_grasping(a) for a in actors], 1).any(-1)

    def cached_on_poses(self, name: str, actors: Sequence[Actor], compute):
        """``compute()``, computed again only when one of ``actors`` moved since the last call for
        ``name`` (a step asks a multi-grasp task's placement test many times)."""
        raw = torch.stack([a.pose.raw_pose for a in actors], 1)
        cache = self.__dict__.setdefault("_pose_cache", {})
        hit = cache.get(name)
        if hit is not None and hit[0].shape == raw.shape and torch.equal(hit[0], raw):
            return hit[1]
        out = compute()
        cache[name] = (raw.clone(), out)
        return out

    @property
    def task_description(self) -> list[str]:
        return [
            self.DESCRIPTIONS[int(d)].format(**self._description_fields(b))
            for b, d in enumerate(self.description_index.tolist())
        ]

    def _description_fields(self, b: int) -> dict[str, str]:
        return {"variation": self.VARIATIONS[int(self.variation_index[b])]}

    #: Gripper command while approaching the grasp (pd_joint_pos: +1 = fully open, 8 cm between
    #: the pads). A task whose target has an inner wall near the open jaw lowers it.
    GRASP_OPENING = 1.0

    @property
    def grasp_opening(self) -> float:
        return self.GRASP_OPENING

    def reference_grasp(self) -> Pose:
        """(B) stable TCP grasp pose of the target in the world frame."""
        raise NotImplementedError

    def placement_waypoints(self) -> list[Pose]:
        """World poses the grasped target object should pass through; the last is the release."""
        raise NotImplementedError

    def _is_placed(self) -> torch.Tensor:
        """(B,) bool: the target sits where the task wants it (geometry only)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ evaluation
    def evaluate(self):
        placed = self._is_placed()
        grasped = self.is_target_grasped()
        actors, idx = self._target_actors()
        static = torch.stack([a.is_static(lin_thresh=1e-2, ang_thresh=0.5) for a in actors], 0)
        static = static[idx, torch.arange(self.num_envs, device=self.device)]
        return {
            "success": placed & ~grasped & static,
            "is_placed": placed,
            "is_grasped": grasped,
            "is_static": static,
        }

    def _get_obs_extra(self, info: dict):
        obs = dict(tcp_pose=self.agent.tcp.pose.raw_pose)
        if "state" in self.obs_mode:
            obs.update(
                target_pose=self.target_actor_pose.raw_pose,
                goal_pose=self.placement_waypoints()[-1].raw_pose,
                tcp_to_target_pos=self.target_actor_pose.p - self.agent.tcp.pose.p,
            )
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        tcp = self.agent.tcp.pose.p
        grasp = self.reference_grasp().p
        reward = 1 - torch.tanh(5 * torch.linalg.norm(tcp - grasp, dim=-1))
        grasped = info["is_grasped"]
        goal = self.placement_waypoints()[-1].p
        to_goal = torch.linalg.norm(self.target_actor_pose.p - goal, dim=-1)
        reward = reward + grasped.float() + (1 - torch.tanh(5 * to_goal)) * (grasped | info["is_placed"]).float()
        reward = reward + info["is_placed"].float()
        reward[info["success"]] = 5.0
        return reward

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs=obs, action=action, info=info) / 5.0
