"""GraspCorrect as a controller hook: a wrapper around any ManiSkill Panda env.

Each step the wrapper looks at the policy's action. The grasp moment t(g) is the step at which the
policy commands the jaws to close while they are open and the TCP is near a movable object
(:class:`GraspTrigger`); the policy is not asked. Then, for that env:

1. **frames**: o_t(g) is rendered now; o_t(g)-W is rendered from a ring of snapshots (the whole
   simulator state, or only the arm's joints: no rendering until a grasp), then the state is put
   back;
2. **detection** (:class:`~ms_graspcorrect.detection.GraspDetector`) on o_t(g)-W;
3. **goal image** (:class:`~ms_graspcorrect.goal.GoalComposer`) from both frames and the contacts;
4. **action**: the corrected TCP pose from a route (``geometric`` from the 3D contacts, ``gcbc``
   from the goal image, ``oracle`` for evaluation), checked against a bound on how far it moves
   the grasp and for IK reachability;
5. **execution**: open, back off, re-approach, close, as joint targets from batched IK, sent as
   actions of the env's control mode over the next steps (one env step per wrapper step; the
   policy's actions for that env are ignored until the jaws have closed again).

Any failure (a stage raising, a stage over its time budget, no goal image for a route that needs
one, a corrected pose too far or unreachable) keeps the policy's own grasp: its action is
executed unchanged and the record says why. Records go to ``info["graspcorrect"]``, to
``<log_dir>/corrections.jsonl`` with the stage images, and optionally to a rerun recording.
"""

from __future__ import annotations

import json
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from ms_graspcorrect.cameras import PRE_GRASP_WINDOW, capture
from ms_graspcorrect.detection.detector import DetectionConfig, GraspDetector
from ms_graspcorrect.detection.geometry import ObjectView
from ms_graspcorrect.goal import GoalComposer, GoalConfig
from ms_graspcorrect.grasp_moment import HAND_CAMERA, robot_segmentation_ids
from ms_graspcorrect.jsonl import append_row
from ms_graspcorrect.kinematics import PandaIK, matrix_to_quat
from ms_graspcorrect.motion import plan_joint_path

from .control import check_control_mode, control_action
from .routes import ActionRoute, CorrectionContext, make_route

STOCK_DESCRIPTIONS = {
    "StackCube-v1": "stack the red cube on top of the green cube",
    "PickCube-v1": "pick up the cube and move it to the goal position",
    "PegInsertionSide-v1": "pick up the peg and insert it into the hole in the box",
    "PlugCharger-v1": "pick up the charger and plug it into the receptacle",
}


SNAPSHOTS = ("physx", "full", "robot")


@dataclass(frozen=True)
class CorrectionConfig:
    """How the hook triggers, bounds and executes a correction.

    Attributes:
        route: ``geometric`` (default; no weights), ``gcbc`` (needs ``checkpoint``) or ``oracle``.
        checkpoint: GCBC checkpoint path for ``route="gcbc"``.
        grasp_depth: for the geometric route, ``contacts`` (default: the detector's depth) or
            ``policy`` (keep the policy's depth along the approach axis when within 1 cm of the
            contacts'; measured worse, docs/results.md).
        window: W, steps between the pre-grasp frame and t(g) (the paper: 10).
        close_below: a gripper command below this is "close" (ManiSkill's Panda: -1 closed, +1 open).
        open_above: the jaws count as open when each finger joint is above this (m; max 0.04).
        near: the TCP must be within this distance (m) of a movable actor's origin.
        max_shift: a corrected TCP further than this (m) from the policy's is refused.
        max_turn_deg: a corrected TCP turned further than this about any axis is refused.
        min_shift, min_turn_deg: a corrected TCP closer than both of these to the policy's is not
            worth a re-grasp (the offline detector's median contact error is ~5 mm): the policy's
            grasp is kept, as ``already-stable``.
        stage_budget_s: a correction whose frames + detection + goal + action stages took longer
            (local compute and VLM time together) is abandoned.
        back_off: how far (m) the open hand rises along the approach axis before re-approaching.
        descend_steps, settle_steps, close_steps: control steps of the final descent, of holding
            still before closing, and of closing.
        snapshot: what the ring keeps each step for the pre-grasp frame. ``physx`` (default): the
            CPU physics system's packed state (``PhysxCpuSystem.pack``, a few us a step), the whole
            scene exactly; on the GPU backend, which cannot pack, it falls back to ``full``.
            ``full``: ManiSkill's ``get_state_dict`` (0.2-0.8 ms a step here). ``robot``: the joint
            positions only (4-17 us a step here); o_t(g)-W is then rendered with the arm where it was and
            the objects where they are at t(g).
        compose_goal: compose the goal image even when the route does not need it (for the record).
        max_corrections: per env and episode.
        log_dir: write corrections.jsonl and the stage images here.
        rerun_path: also write a rerun recording (.rrd) here.
    """

    route: str = "geometric"
    checkpoint: str | None = None
    grasp_depth: str = "contacts"
    window: int = PRE_GRASP_WINDOW
    close_below: float = 0.0
    open_above: float = 0.015
    near: float = 0.10
    max_shift: float = 0.06
    max_turn_deg: float = 60.0
    min_shift: float = 0.005
    min_turn_deg: float = 5.0
    stage_budget_s: float = 60.0
    back_off: float = 0.05
    descend_steps: int = 10
    settle_steps: int = 3
    close_steps: int = 8
    snapshot: str = "physx"
    compose_goal: bool = True
    max_corrections: int = 1
    log_dir: str | None = None
    rerun_path: str | None = None

    def __post_init__(self):
        if self.window < 1:
            raise ValueError(f"window must be >= 1; got {self.window}")
        if self.snapshot not in SNAPSHOTS:
            raise ValueError(f"snapshot must be one of {', '.join(SNAPSHOTS)}; got {self.snapshot!r}")
        if self.max_shift <= 0 or self.max_turn_deg <= 0 or self.stage_budget_s <= 0:
            raise ValueError("max_shift, max_turn_deg and stage_budget_s must be > 0")
        if not (0 <= self.min_shift < self.max_shift and 0 <= self.min_turn_deg < self.max_turn_deg):
            raise ValueError("need 0 <= min_shift < max_shift and 0 <= min_turn_deg < max_turn_deg")


@dataclass
class CorrectionRecord:
    """One grasp moment of one env: what each stage did and what was executed."""

    env: int
    episode: int
    step: int
    route: str
    outcome: str = "pending"  # corrected | kept-policy-grasp | pending
    reason: str = ""
    seconds: dict = field(default_factory=dict)
    vlm_calls: int = 0
    target: str = ""
    description: str = ""
    policy_tcp: list | None = None  # (4, 4) world
    corrected_tcp: list | None = None
    shift_mm: float | None = None
    turn_deg: float | None = None
    contacts: list | None = None
    detection_ok: bool | None = None
    goal_ok: bool | None = None
    goal_reason: str = ""
    executed_steps: int = 0
    pre_frame_steps: int = 0  # how many steps before t(g) the pre-grasp frame is (W, or fewer early on)
    images: dict = field(default_factory=dict, repr=False)  # name -> RGB array (not serialised)

    def to_json(self) -> dict:
        return {k: v for k, v in asdict(self).items() if k != "images"}


class GraspTrigger:
    """Per env: the action closes the jaws, they are open now, and the TCP is near a movable actor."""

    def __init__(self, close_below: float = 0.0, open_above: float = 0.015, near: float = 0.10):
        self.close_below, self.open_above, self.near = close_below, open_above, near

    def __call__(self, env, action: torch.Tensor) -> torch.Tensor:
        u = env.unwrapped
        closing = action[:, -1] < self.close_below
        if not closing.any():  # the common case, decided without touching the simulator
            return closing
        fingers = u.agent.robot.get_qpos()[:, -2:]
        is_open = (fingers > self.open_above).all(-1).to(closing.device)
        near = nearest_movable(u)[1] < self.near
        return closing & is_open & near.to(closing.device)


def movable_actors(u) -> list:
    return [a for a in u.scene.actors.values() if getattr(a, "px_body_type", "") == "dynamic"]


def nearest_movable(u) -> tuple[list, torch.Tensor, torch.Tensor]:
    """Movable actors, per env the distance from the TCP to the nearest one's origin, and its index."""
    actors = movable_actors(u)
    tcp = u.agent.tcp.pose.p
    if not actors:
        inf = torch.full((tcp.shape[0],), float("inf"), device=tcp.device)
        return actors, inf, torch.zeros_like(inf, dtype=torch.long)
    d = torch.stack([torch.linalg.norm(a.pose.p.to(tcp.device) - tcp, dim=-1) for a in actors], -1)
    dist, idx = d.min(-1)
    return actors, dist, idx


def grasp_target(u, b: int) -> tuple[int, str, str]:
    """(segmentation id, name, instruction) of env ``b``'s grasp target."""
    from ms_graspcorrect.tasks.base import GraspTaskEnv

    if isinstance(u, GraspTaskEnv):
        actors, idx = u._target_actors()
        return int(u.target_segmentation_id[b]), actors[int(idx[b])].name, u.task_description[b]
    actors, _, idx = nearest_movable(u)
    actor = actors[int(idx[b])]
    env_id = u.spec.id if getattr(u, "spec", None) is not None else type(u).__name__
    desc = STOCK_DESCRIPTIONS.get(env_id, f"pick up the {actor.name}")
    return int(actor.per_scene_id[b]), actor.name, desc


class GraspCorrect(gym.Wrapper):
    """Wrap a ManiSkill Panda env (panda_wristcam, any obs mode) so that its policy's grasps are
    corrected at the grasp moment.

    Example::

        env = GraspCorrect(gym.make("PickCube-v1", robot_uids="panda_wristcam", control_mode="pd_joint_pos"))
        obs, info = env.reset(seed=0)
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        info.get("graspcorrect")   # the correction records of this step, if any
    """

    def __init__(self, env, config: CorrectionConfig | None = None, detector: GraspDetector | None = None,
                 composer: GoalComposer | None = None, route: ActionRoute | None = None):
        super().__init__(env)
        self.config = c = config or CorrectionConfig()
        u = env.unwrapped
        check_control_mode(env)
        if HAND_CAMERA not in u.scene.sensors:
            raise ValueError(f"GraspCorrect needs the hand camera {HAND_CAMERA!r}: make the env with "
                             f"robot_uids='panda_wristcam' (it has {sorted(u.scene.sensors)})")
        self.detector = detector or GraspDetector(config=DetectionConfig())
        self.composer = composer or GoalComposer(GoalConfig())
        self.route = route or make_route(c.route, c.checkpoint, c.grasp_depth)
        self.trigger = GraspTrigger(c.close_below, c.open_above, c.near)
        self.ik = PandaIK(device=u.device)
        self._states: deque = deque(maxlen=c.window + 1)
        can_pack = callable(getattr(u.scene.px, "pack", None))
        self.snapshot = "full" if c.snapshot == "physx" and not can_pack else c.snapshot
        self._episode = -1
        self._rerun = None
        self._warm = False
        self.records: list[CorrectionRecord] = []  # every record of this wrapper's life
        self._reset_buffers()

    # ------------------------------------------------------------------ episode
    def _reset_buffers(self):
        b = self.env.unwrapped.num_envs
        self._states.clear()
        self._t = 0
        self._count = np.zeros(b, int)
        self._queue: list[torch.Tensor | None] = [None] * b
        self._queue_pos = np.zeros(b, int)
        self._active: list[CorrectionRecord | None] = [None] * b
        self._last_open = torch.ones(b)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._episode += 1
        self._reset_buffers()
        if not self._warm:
            # The first render of a process compiles shaders (10-60 s on a CPU); do it here, not at
            # the first grasp, so that it does not count against the stage budget.
            capture(self.env, [HAND_CAMERA])
            self._warm = True
        return obs, info

    @property
    def correcting(self) -> np.ndarray:
        """(B,) bool: the env is executing a correction (the policy's actions are ignored)."""
        return np.array([q is not None for q in self._queue])

    # ------------------------------------------------------------------ step
    def step(self, action):
        u = self.env.unwrapped
        a = torch.as_tensor(action, dtype=torch.float32).reshape(u.num_envs, -1).clone()
        self._states.append(self._take_snapshot())
        opening = a[:, -1] >= self.config.close_below
        self._last_open = torch.where(opening.cpu(), a[:, -1].cpu(), self._last_open)
        events = []
        fire = self.trigger(self.env, a.to(u.device)).cpu().numpy()
        for b in np.nonzero(fire & ~self.correcting & (self._count < self.config.max_corrections))[0]:
            self._count[b] += 1
            events.append(self._start(int(b), a))
        if self.correcting.any():
            a = self._queued_actions(a)
        obs, reward, terminated, truncated, info = self.env.step(a.to(u.device))
        self._t += 1
        events += self._advance_queues()
        if events:
            info["graspcorrect"] = [r.to_json() for r in events]
        return obs, reward, terminated, truncated, info

    def _take_snapshot(self):
        u = self.env.unwrapped
        if self.snapshot == "physx":
            return u.scene.px.pack()
        return u.agent.robot.get_qpos().clone() if self.snapshot == "robot" else u.get_state_dict()

    def _restore_snapshot(self, state) -> None:
        u = self.env.unwrapped
        if self.snapshot == "physx":
            u.scene.px.unpack(state)
        elif self.snapshot == "robot":
            u.agent.robot.set_qpos(state)
        else:
            u.set_state_dict(state)

    def _queued_actions(self, policy_action: torch.Tensor) -> torch.Tensor:
        targets = torch.zeros(policy_action.shape[0], 8)
        busy = torch.zeros(policy_action.shape[0], dtype=torch.bool)
        for b, q in enumerate(self._queue):
            if q is not None:
                targets[b], busy[b] = q[self._queue_pos[b]], True
        planned = control_action(self.env, self.ik, targets).cpu()
        return torch.where(busy[:, None], planned, policy_action)

    def _advance_queues(self) -> list[CorrectionRecord]:
        done = []
        for b, q in enumerate(self._queue):
            if q is None:
                continue
            self._queue_pos[b] += 1
            if self._queue_pos[b] >= q.shape[0]:
                rec = self._active[b]
                rec.outcome, rec.executed_steps = "corrected", int(q.shape[0])
                self._queue[b], self._active[b] = None, None
                self._log(rec)
                done.append(rec)
        return done

    # ------------------------------------------------------------------ correction
    def _start(self, b: int, action: torch.Tensor) -> CorrectionRecord:
        rec = CorrectionRecord(env=b, episode=self._episode, step=self._t, route=self.route.name)
        t_all = time.perf_counter()
        try:
            plan = self._correct(b, action, rec)
        except Exception as e:  # any stage failing keeps the policy's grasp
            plan = None
            rec.reason = rec.reason or f"{type(e).__name__}: {e}"
        rec.seconds["total"] = round(time.perf_counter() - t_all, 4)
        if plan is None:
            rec.outcome = "kept-policy-grasp"
            self._log(rec)
        else:
            self._queue[b], self._queue_pos[b], self._active[b] = plan, 0, rec
        return rec

    def _stage(self, rec: CorrectionRecord, name: str, t0: float) -> None:
        rec.seconds[name] = round(time.perf_counter() - t0, 4)
        spent = sum(v for k, v in rec.seconds.items() if k != "total")
        if spent > self.config.stage_budget_s:
            rec.reason = f"over the time budget after {name}: {spent:.1f} s > {self.config.stage_budget_s:.1f} s"
            raise TimeoutError(rec.reason)

    def _correct(self, b: int, action: torch.Tensor, rec: CorrectionRecord) -> torch.Tensor | None:
        c, u = self.config, self.env.unwrapped
        t0 = time.perf_counter()
        target_id, rec.target, rec.description = grasp_target(u, b)
        robot_ids = robot_segmentation_ids(self.env)
        # Frames: o_t(g)-W from the oldest snapshot in the ring, then o_t(g); the state is put back.
        now = self._states[-1]
        rec.pre_frame_steps = len(self._states) - 1
        self._restore_snapshot(self._states[0])
        pre = capture(self.env, [HAND_CAMERA])[HAND_CAMERA][b]
        tcp_pre = u.agent.tcp.pose.to_transformation_matrix()[b].cpu().numpy()
        self._restore_snapshot(now)
        frame = capture(self.env, [HAND_CAMERA])[HAND_CAMERA][b]
        rec.images.update(pre_grasp=pre.rgb[0], grasp=frame.rgb[0])
        tcp = u.agent.tcp.pose.to_transformation_matrix()[b].cpu().numpy().astype(np.float64)
        base = u.agent.robot.pose
        rec.policy_tcp = tcp.round(5).tolist()
        self._stage(rec, "frames", t0)

        t0 = time.perf_counter()
        pre_mask = pre.segmentation[0] == target_id
        det = self.detector.detect(ObjectView.from_frame(pre, pre_mask), rec.description, tcp_pre[:3, 1],
                                   base.p[b].cpu().numpy(), keep_images=c.log_dir is not None)
        rec.detection_ok, rec.vlm_calls = det.ok, det.vlm_calls
        for k, img in det.images.items():
            rec.images[f"detection_{k}"] = img
        self._stage(rec, "detection", t0)
        if not det.ok:
            rec.reason = f"detection failed: {det.reason}"
            return None
        contacts = np.array([det.left_world, det.right_world], dtype=np.float64)
        rec.contacts = contacts.round(5).tolist()

        t0 = time.perf_counter()
        goal = None
        if self.route.needs_goal_image or c.compose_goal:
            seg = frame.segmentation[0]
            goal = self.composer.compose(frame, contacts, tcp, seg == target_id, np.isin(seg, robot_ids),
                                         pre_frame=pre, pre_object_mask=pre_mask)
            rec.goal_ok, rec.goal_reason = goal.ok, goal.reason
            if goal.ok:
                rec.images.update(goal=goal.rgb, background=goal.background)
        self._stage(rec, "goal", t0)
        if self.route.needs_goal_image and not (goal and goal.ok):
            rec.reason = f"no goal image: {goal.reason if goal else 'not composed'}"
            return None

        t0 = time.perf_counter()
        base_m = base.to_transformation_matrix()[b].cpu().numpy().astype(np.float64)
        local = np.linalg.inv(base_m) @ tcp
        ctx = CorrectionContext(env=self.env, b=b, frame=frame, pre_frame=pre, tcp_world=tcp,
                                action=np.r_[local[:3, 3], matrix_to_quat(torch.as_tensor(local[None, :3, :3]))[0].numpy(), 1.0],
                                contacts=contacts,
                                goal=goal)
        corrected = np.asarray(self.route.corrected_pose(ctx), dtype=np.float64)
        rec.corrected_tcp = corrected.round(5).tolist()
        rec.shift_mm = round(float(np.linalg.norm(corrected[:3, 3] - tcp[:3, 3])) * 1000, 2)
        turn = np.degrees(np.arccos(np.clip((np.trace(corrected[:3, :3].T @ tcp[:3, :3]) - 1) / 2, -1, 1)))
        rec.turn_deg = round(float(turn), 2)
        self._stage(rec, "action", t0)
        if not np.isfinite(corrected).all():
            rec.reason = "the corrected pose is not finite"
            return None
        if rec.shift_mm > c.max_shift * 1000 or rec.turn_deg > c.max_turn_deg:
            rec.reason = (f"the corrected grasp is too far from the policy's: {rec.shift_mm:.0f} mm, {rec.turn_deg:.0f} deg "
                          f"(bounds {c.max_shift * 1000:.0f} mm, {c.max_turn_deg:.0f} deg)")
            return None
        if rec.shift_mm < c.min_shift * 1000 and rec.turn_deg < c.min_turn_deg:
            rec.reason = (f"already-stable: the corrected grasp is within {c.min_shift * 1000:.0f} mm and "
                          f"{c.min_turn_deg:.0f} deg of the policy's ({rec.shift_mm:.1f} mm, {rec.turn_deg:.1f} deg)")
            return None

        t0 = time.perf_counter()
        plan = self._plan(b, tcp, corrected, float(action[b, -1]))
        self._stage(rec, "plan", t0)
        return plan

    def _plan(self, b: int, tcp: np.ndarray, corrected: np.ndarray, close_cmd: float) -> torch.Tensor | None:
        """(T, 8) joint targets: back off, above the corrected grasp, descend, settle, close."""
        from mani_skill.utils.structs.pose import Pose

        c, u = self.config, self.env.unwrapped
        now = u.agent.tcp.pose.to_transformation_matrix().cpu().numpy().astype(np.float64)

        def lifted(m: np.ndarray) -> np.ndarray:
            out = m.copy()
            out[:3, 3] -= c.back_off * m[:3, 2]  # back along the approach axis
            return out

        def batch(m_b: np.ndarray) -> Pose:
            ms = now.copy()
            ms[b] = m_b
            q = matrix_to_quat(torch.as_tensor(ms[:, :3, :3]))
            return Pose.create_from_pq(p=torch.as_tensor(ms[:, :3, 3], dtype=torch.float32), q=q.float())

        opening = float(self._last_open[b])
        segments = [(batch(lifted(tcp)), None, opening), (batch(lifted(corrected)), None, opening),
                    (batch(corrected), c.descend_steps, opening), (batch(corrected), c.settle_steps, opening),
                    (batch(corrected), c.close_steps, close_cmd)]
        path = plan_joint_path(u.agent, self.ik, segments)
        if bool(path.ik_failed[b]):
            # The other wrist turn of the same grasp (pi about the approach axis).
            flip = np.diag([-1.0, -1.0, 1.0, 1.0])
            segments = [segments[0]] + [(batch(m), n_, g) for m, (_, n_, g) in
                                        zip([lifted(corrected @ flip)] + [corrected @ flip] * 3, segments[1:])]
            path = plan_joint_path(u.agent, self.ik, segments)
            if bool(path.ik_failed[b]):
                raise ValueError("the corrected grasp is unreachable (IK failed for both wrist turns)")
        return path.targets[:, b].cpu()

    # ------------------------------------------------------------------ records
    def _log(self, rec: CorrectionRecord) -> None:
        self.records.append(rec)
        c = self.config
        if c.log_dir is not None:
            folder = Path(c.log_dir)
            folder.mkdir(parents=True, exist_ok=True)
            img_dir = folder / "images" / f"ep{rec.episode:04d}_env{rec.env}_step{rec.step}"
            from ms_graspcorrect.visualize import save_png

            if rec.images:
                img_dir.mkdir(parents=True, exist_ok=True)
                for name, img in rec.images.items():
                    save_png(img_dir / f"{name}.png", img)
            with (folder / "corrections.jsonl").open("a") as f:
                append_row(f, rec.to_json())
        if c.rerun_path is not None:
            self._log_rerun(rec)

    def _log_rerun(self, rec: CorrectionRecord) -> None:
        import rerun as rr

        if self._rerun is None:
            self._rerun = rr.RecordingStream("ms-graspcorrect")
            Path(c_path := self.config.rerun_path).parent.mkdir(parents=True, exist_ok=True)
            self._rerun.save(c_path)
        r = self._rerun
        r.set_time("episode", sequence=rec.episode)
        r.set_time("step", sequence=rec.step)
        root = f"env{rec.env}"
        for name, img in rec.images.items():
            r.log(f"{root}/images/{name}", rr.Image(img))
        if rec.contacts is not None:
            r.log(f"{root}/world/contacts", rr.Points3D(np.asarray(rec.contacts), radii=0.004,
                                                        colors=[[255, 0, 0], [0, 0, 255]]))
        for name, m in (("policy_tcp", rec.policy_tcp), ("corrected_tcp", rec.corrected_tcp)):
            if m is not None:
                m = np.asarray(m)
                r.log(f"{root}/world/{name}", rr.Transform3D(translation=m[:3, 3], mat3x3=m[:3, :3]))
        r.log(f"{root}/log", rr.TextLog(json.dumps({k: v for k, v in rec.to_json().items()
                                                    if k not in ("policy_tcp", "corrected_tcp")})))
        r.flush()

    def close(self):
        if self._rerun is not None:
            self._rerun.flush()
        return super().close()


