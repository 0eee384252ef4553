"""GraspCorrect as a controller hook: a wrapper around any ManiSkill Panda env.

Each step the wrapper looks at the policy's action. The grasp moment t(g) is the step at which the
policy commands open jaws to close around a movable object seen between them by the hand camera
(:mod:`.trigger`); the policy is not asked. Then, for that env:

1. **frames**: o_t(g) is the trigger's render; o_t(g)-W is rendered from a ring of snapshots
   (:mod:`.snapshots`: the whole simulator state, or only the arm's joints; no rendering until a
   grasp); every frame as the hook's camera gives it (:mod:`.seeing`: exact, or modelled sensing);
2. **target and object**: the object between the jaws (:mod:`.target`), back-projected from
   o_t(g)-W (:class:`~.stability.ObjectModel`); where that view cuts it off, its frame (centre,
   axes, which end is which) also from earlier frames (:mod:`.wide_view`);
3. **keep or correct** (:mod:`.grasp_choice`): the policy's grasp is scored by the stability model
   (:mod:`.stability`), the task's grasp prior (:mod:`.grasp_prior`) and, where the prior has
   one, its success model (:mod:`.success_model`); a stable grasp the prior accepts and from
   which the task is predicted to succeed nearly as well as from its best grasp is kept. Otherwise the detection stage (:class:`~ms_graspcorrect.detection.GraspDetector`)
   and the action route (``geometric`` from its 3D contacts, ``gcbc`` from the goal image; :mod:`.proposal`) propose
   a grasp, taken when stable and well inside the prior (``strategy="gated"``), else the nearest
   stable grasp is (``oracle``: the task's reference grasp, for evaluation, unscored);
4. **goal image** (:class:`~ms_graspcorrect.goal.GoalComposer`) from both frames and the chosen
   contacts, when asked for;
5. **execution** (:mod:`.execution`): open, back off, hold, look again (:mod:`.look_again`: the
   grasp follows an object that moved since o_t(g)-W), re-approach, close, as joint targets from
   batched IK, sent as actions of the env's control mode over the next steps (the policy's
   actions for that env are ignored until the jaws have closed again), or, with ``blocking``,
   all inside the one ``step`` call that triggered.

Any failure (a stage raising, a stage over its time budget, a corrected pose too far or
unreachable) keeps the policy's own grasp: its action is executed unchanged and the record says
why. Records go to ``info["graspcorrect"]``, to ``<log_dir>/corrections.jsonl`` with the stage
images, and optionally to a rerun recording.
"""

from __future__ import annotations

import time
import traceback
import warnings
from collections import deque

import gymnasium as gym
import numpy as np
import torch

from ms_graspcorrect.cameras import capture
from ms_graspcorrect.detection.detector import GraspDetector
from ms_graspcorrect.detection.geometry import ObjectView
from ms_graspcorrect.goal import GoalComposer
from ms_graspcorrect.grasp_moment import HAND_CAMERA, robot_segmentation_ids
from ms_graspcorrect.kinematics import PandaIK

from .config import CorrectionConfig
from .control import check_control_mode, control_action
from .execution import check_correction, plan_regrasp
from .grasp_choice import choose_grasp, gate_on_frame, route_override
from .grasp_prior import ObjectFrame, resolve_prior
from .proposal import compose_goal, route_candidates, route_proposal
from .recording import OUTER_RECORDER_MESSAGE, outer_recorder
from .records import CorrectionRecord, RecordWriter
from .routes import ActionRoute, is_learned, is_reference, make_route
from .seeing import HookEyes
from .look_again import follow_object
from .tipping import tipped
from .twin_env import TwinEnv
from .snapshots import SnapshotRing
from .stability import ObjectModel
from .target import grasp_target, task_id
from .trigger import GraspTrigger, grasp_limit
from .wide_view import WIDE_STEPS

class GraspCorrect(gym.Wrapper):
    """Wrap a ManiSkill Panda env (panda_wristcam, any obs mode) so that its policy's grasps are
    corrected at the grasp moment.

    Example::

        env = GraspCorrect(gym.make("PickCube-v1", robot_uids="panda_wristcam", control_mode="pd_joint_pos"),
                           CorrectionConfig(blocking=True))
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
        if c.blocking and u.num_envs > 1:
            raise ValueError("blocking=True runs one env's correction inside step(), which a batch of envs shares; "
                             "use blocking=False with num_envs > 1, or make_vector_env (a hook per env)")
        if HAND_CAMERA not in u.scene.sensors:
            raise ValueError(f"GraspCorrect needs the hand camera {HAND_CAMERA!r}: make the env with "
                             f"robot_uids='panda_wristcam' (it has {sorted(u.scene.sensors)})")
        self.detector = detector or GraspDetector(config=c.detection)
        self.composer = composer or GoalComposer(c.goal)
        self.route = route or make_route(c.route, c.checkpoint, c.grasp_depth)
        self.prior = resolve_prior(c.grasp_prior, task_id(u))
        self.trigger = GraspTrigger(c.trigger)
        self.ik = PandaIK(device=u.device)
        self.snapshots = SnapshotRing(env, c.snapshot, c.window, max(WIDE_STEPS) if c.whole_view else 0)
        self.snapshot = self.snapshots.kind
        self.twin = TwinEnv(env, HAND_CAMERA, self.snapshots.kind)
        self.eyes = HookEyes(c.sensing, c.perception)  # what the hook sees (:mod:`.seeing`)
        self._episode = -1
        self.writer = RecordWriter(c)
        self._warm = False
        # The latest records of this wrapper's life (config.max_records of them; None: all).
        self.records: deque[CorrectionRecord] = deque(maxlen=c.max_records)
        self._reset_buffers()

    # ------------------------------------------------------------------ episode
    def _reset_buffers(self):
        b = self.env.unwrapped.num_envs
        self.snapshots.clear()
        self._t = 0
        self._count = np.zeros(b, int)  # grasps handled this episode
        self._released = np.ones(b, bool)  # the jaws were commanded open since the last grasp moment
        self._limit = grasp_limit(self.env.unwrapped, self.config.max_corrections)
        self._queue: list[torch.Tensor | None] = [None] * b
        self._queue_pos = np.zeros(b, int)
        self._active: list[CorrectionRecord | None] = [None] * b
        self._look: list[dict | None] = [None] * b  # what the second look needs, until it is taken
        self._last_open = torch.ones(b)

    def reset(self, **kwargs):
        if outer_recorder(self) is not None:  # it would record the policy's ignored actions
            raise ValueError(OUTER_RECORDER_MESSAGE)
        for b, rec in enumerate(self._active):  # a correction the episode's end cut off
            if rec is not None:
                rec.outcome, rec.executed_steps = "interrupted", int(self._queue_pos[b])
                self._log(rec)
        obs, info = self.env.reset(**kwargs)
        self.twin.begin_episode(kwargs)
        self._episode += 1
        self.eyes.reset(self.env, kwargs.get("seed"), self._episode)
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
        """One env step; with ``blocking``, a triggered correction's whole execution too. Then the
        reward is the sum over the env steps this call ran, ``info["graspcorrect_substeps"]``
        counts them (the correction's executed steps), ``info["graspcorrect"]`` lists every record
        of the call, and the observation, termination and the rest of ``info`` are the last
        step's."""
        obs, reward, terminated, truncated, info = self._step_once(action)
        if not self.config.blocking or not self.correcting.any():
            return obs, reward, terminated, truncated, info
        events, substeps = list(info.get("graspcorrect", [])), 1
        while self.correcting.any() and not bool(torch.as_tensor(terminated | truncated).any()):
            obs, r, terminated, truncated, info = self._step_once(action)
            reward, substeps = reward + r, substeps + 1
            events += info.get("graspcorrect", [])
        if events:
            info["graspcorrect"] = events
        info["graspcorrect_substeps"] = substeps
        return obs, reward, terminated, truncated, info

    def _step_once(self, action):
        u = self.env.unwrapped
        a = torch.as_tensor(action, dtype=torch.float32).reshape(u.num_envs, -1).clone()
        self.snapshots.take()
        opening = a[:, -1] >= self.config.close_below
        self._last_open = torch.where(opening.cpu(), a[:, -1].cpu(), self._last_open)
        self._released |= opening.cpu().numpy()
        events = []
        # One grasp moment per grasp: a grasp kept closes over several steps with the jaws still
        # open, so the hook re-arms only once the policy has commanded them open again.
        armed = ~self.correcting & (self._count < self._limit) & self._released
        finite = torch.isfinite(a).all(-1).cpu().numpy()
        if not finite.all():  # nothing to judge a grasp by: the env gets the action untouched
            warnings.warn(f"non-finite action for env(s) {np.nonzero(~finite)[0].tolist()}: passed on uncorrected", stacklevel=2)
        closing = self.trigger.closing_open_jaws(self.env, a) & armed & finite
        if closing.any():
            frame = self.eyes.see(shot := capture(self.env, [HAND_CAMERA])[HAND_CAMERA])
            for b in np.nonzero(closing)[0]:
                seen, between = self.eyes.between_jaws(self.trigger, self.env, shot, frame, int(b))
                if between:
                    events.append(self._start(int(b), a, seen[int(b)], between))
                    self._count[b] += 1
                    self._released[b] = False
        if self.correcting.any():
            a = self._queued_actions(a)
        obs, reward, terminated, truncated, info = self.env.step(a.to(u.device))
        self._t += 1
        events += self._advance_queues()
        if events:
            info["graspcorrect"] = [r.to_json() for r in events]
        return obs, reward, terminated, truncated, info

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
            if self._look[b] is not None and self._queue_pos[b] >= self._look[b]["at"]:
                self._look_again(b)
                q = self._queue[b]
            if self._queue_pos[b] >= q.shape[0]:
                rec = self._active[b]
                rec.outcome, rec.executed_steps = "corrected", int(q.shape[0])
                self._queue[b], self._active[b] = None, None
                self._log(rec)
                done.append(rec)
        return done

    # ------------------------------------------------------------------ correction
    def _start(self, b: int, action: torch.Tensor, frame, between: dict) -> CorrectionRecord:
        rec = CorrectionRecord(env=b, episode=self._episode, step=self._t, route=self.route.name, grasp=int(self._count[b]))
        t_all = time.perf_counter()
        error = None
        try:
            plan = self._correct(b, action, rec, frame, between)
        except TimeoutError:  # _stage set the reason
            plan = None
        except (ValueError, RuntimeError, OSError) as e:  # an expected stage failure: the policy's grasp goes ahead
            plan = None
            rec.reason = f"{rec.reason}; {type(e).__name__}: {e}" if rec.reason else f"{type(e).__name__}: {e}"
        except Exception as e:  # a bug: still fail safe, but say so (outcome "error")
            plan, error = None, e
            rec.reason = f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=6)}"
        rec.seconds["total"] = round(time.perf_counter() - t_all, 4)
        if plan is None:
            rec.outcome = "error" if error is not None else "kept-policy-grasp"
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

    def _correct(self, b: int, action: torch.Tensor, rec: CorrectionRecord, frame, between: dict) -> torch.Tensor | None:
        c, u = self.config, self.env.unwrapped
        t0 = time.perf_counter()
        target_id, rec.target, rec.description = grasp_target(u, b, between)
        if c.keep_from_grasp_frame and self._kept_at_grasp_frame(b, rec, frame, target_id, t0):
            return None
        # Frames: o_t(g) is the trigger's; o_t(g)-W from the oldest snapshot in the ring (under
        # imperfect sensing, an earlier one where the segmenter or the depth failed on it).
        rec.pre_frame_steps, (pre, tcp_pre, rec.pre_frame_from), rec.perception = self.eyes.pre_grasp(
            self.env, self.snapshots, self.twin, b, c.pre_frame == "shadow", target_id)
        rec.images.update(pre_grasp=pre.rgb[0], grasp=frame.rgb[0])
        if rec.perception is not None and not rec.perception["trusted"]:
            rec.reason = f"perception-uncertain: confidence {rec.perception['confidence']:.2f} < {c.perception.min_confidence}"
            return None  # too little of the target seen to judge the policy's grasp: it goes ahead
        tcp = u.agent.tcp.pose.to_transformation_matrix()[b].cpu().numpy().astype(np.float64)
        rec.policy_tcp = tcp.round(5).tolist()
        pre_mask = pre.segmentation[0] == target_id
        view = ObjectView.from_frame(pre, pre_mask)
        self._stage(rec, "frames", t0)

        t0 = time.perf_counter()
        half_span = float(u.agent.robot.get_qpos()[b, -2:].mean())
        model = ObjectModel.before_grasp(view, pre.segmentation[0], robot_segmentation_ids(self.env), tcp, c.stability)
        whole = self._whole_view(b, rec, model, target_id, tcp) if c.whole_view else None
        self._stage(rec, "perception", t0)
        base_m = u.agent.robot.pose.to_transformation_matrix()[b].cpu().numpy().astype(np.float64)
        base_yaw = float(np.arctan2(base_m[1, 0], base_m[0, 0]))  # for the side of the object a grasp is on
        stages = dict(b=b, frame=frame, pre=pre, view=view, tcp=tcp, tcp_pre=tcp_pre, base_m=base_m, target_id=target_id)
        frame_pre = None  # the object's frame on o_t(g)-W, when the choice computed it
        if is_reference(self.route):  # the evaluation's upper bound: the reference grasp, unscored
            corrected = self._proposal(rec, stages)
        elif c.strategy == "proposal":  # the first round's behaviour: always the route's grasp
            corrected = self._proposal(rec, stages)
            if corrected is None:
                return None
        else:
            t0 = time.perf_counter()
            proposals, prefer = route_candidates(self.route, self.detector, c, rec, lambda: self._proposal(rec, stages))
            choice = choose_grasp(model, tcp, half_span, self.prior, proposals, prefer, frame=whole, stability=c.stability,
                                  config=c.choice, base_yaw=base_yaw, target=rec.target, known_size=not self.eyes.exact)
            fallback = rec.reason if rec.detection_fallback and rec.reason else ""
            rec.policy_grasp, rec.chosen_grasp = choice.policy, choice.chosen or None
            rec.reason = choice.reason + (f"; {fallback}" if fallback else "")
            self._stage(rec, "choice", t0 + sum(rec.seconds.get(k, 0.0) for k in ("detection", "goal", "route")))
            if choice.keep and c.gcbc_override_mm is not None and is_learned(self.route) \
                    and choice.reason == "policy-grasp-stable":
                pose = self._proposal(rec, stages)  # GCBC knows the task's grasp, the gate only whether it holds
                over = None if pose is None else route_override(model, tcp, half_span, self.prior, pose,
                                                                c.gcbc_override_mm / 1000, stability=c.stability,
                                                                config=c.choice, base_yaw=base_yaw)
                if over is not None:
                    choice, rec.chosen_grasp, rec.reason = over, over.chosen, over.reason
            if choice.keep:
                return None
            tip = tipped(view, ObjectView.from_frame(frame, frame.segmentation[0] == target_id), c.execution)
            if tip:
                rec.reason = f"{tip} ({rec.reason})"
                return None
            if self.eyes.second_view_keeps(self.env, self.snapshots, self.twin, b, c.pre_frame == "shadow", rec,
                                           lambda f: self._gate(f, target_id, tcp, b)):
                return None
            corrected, frame_pre = choice.pose, choice.frame
            half = choice.chosen.get("width_mm", 0.0) / 2000  # the pads where they close on the object
            pads = corrected[:3, 3] + np.outer([-1.0, 1.0], corrected[:3, 1]) * half
            rec.contacts = pads.round(5).tolist()
            if c.compose_goal and rec.goal_ok is None:  # stage 2 for the record: the goal image of the chosen grasp
                t0 = time.perf_counter()
                compose_goal(self.env, self.composer, rec, stages, pads)
                self._stage(rec, "goal", t0)
        t0 = time.perf_counter()
        rec.corrected_tcp = corrected.round(5).tolist()
        rec.shift_mm, rec.turn_deg, refused = check_correction(corrected, tcp, c)
        self._stage(rec, "action", t0)
        if refused:
            rec.reason = refused
            return None

        t0 = time.perf_counter()
        grip = (float(self._last_open[b]), float(action[b, -1]))
        plan, backed_off = plan_regrasp(self.env, self.ik, b, tcp, corrected, *grip, c.back_off, c.descend_steps,
                                        c.settle_steps, c.close_steps, c.release_steps)
        self._stage(rec, "plan", t0)
        if c.look_again and not is_reference(self.route):
            frame_pre = frame_pre if frame_pre is not None else (whole or ObjectFrame.from_model(model))
            self._look[b] = dict(at=backed_off, frame=frame_pre, whole=model.complete or frame_pre.measurable,
                                 corrected=corrected, tcp=tcp, target_id=target_id, grip=grip)
        return plan

    def _whole_view(self, b: int, rec: CorrectionRecord, model: ObjectModel, target_id: int, tcp: np.ndarray):
        """The object's frame, from earlier frames too where o_t(g)-W cuts the object off (:mod:`.wide_view`)."""
        c = self.config
        frame, rec.whole_view_steps = self.eyes.whole_view(self.env, self.snapshots, self.twin, b, c.pre_frame == "shadow",
                                                           rec.pre_frame_steps, target_id, tcp, model, c.min_pixels, c.stability)
        return frame

    def _look_again(self, b: int) -> None:
        """The second look once the hand has backed off (:func:`.look_again.follow_object`)."""
        look, rec = self._look[b], self._active[b]
        self._look[b] = None
        t0 = time.perf_counter()
        pos = int(self._queue_pos[b])
        rec.look_again, plan, corrected = follow_object(self.env, self.ik, self.config, b, look, see=self.eyes.see)
        if plan is not None:
            self._queue[b] = torch.cat([self._queue[b][:pos], plan])
            rec.corrected_tcp = corrected.round(5).tolist()
        rec.seconds["look_again"] = round(time.perf_counter() - t0, 4)

    def _gate(self, frame, target_id: int, tcp: np.ndarray, b: int):
        """The gate alone on one frame (:func:`~.grasp_choice.gate_on_frame`): its choice when it keeps the policy's grasp."""
        u, c = self.env.unwrapped, self.config
        return gate_on_frame(frame, target_id, robot_segmentation_ids(self.env), tcp, float(u.agent.robot.get_qpos()[b, -2:].mean()),
                             self.prior, c.min_pixels, c.stability, c.choice)

    def _kept_at_grasp_frame(self, b: int, rec: CorrectionRecord, frame, target_id: int, t0: float) -> bool:
        """The gate on o_t(g) alone, before any state is restored (``keep_from_grasp_frame``): a grasp
        it keeps is kept without touching the simulator (PhysX's contact caches are not in a packed state)."""
        tcp = self.env.unwrapped.agent.tcp.pose.to_transformation_matrix()[b].cpu().numpy().astype(np.float64)
        choice = self._gate(frame, target_id, tcp, b)
        if choice is not None:
            rec.policy_tcp, rec.policy_grasp, rec.reason = tcp.round(5).tolist(), choice.policy, "policy-grasp-stable (at the grasp frame)"
            rec.images.update(grasp=frame.rgb[0])
            self._stage(rec, "choice", t0)
        return choice is not None

    def _proposal(self, rec: CorrectionRecord, st: dict) -> np.ndarray | None:
        return route_proposal(self.env, self.detector, self.route, self.composer, self.config, rec, st, self._stage)

    # ------------------------------------------------------------------ records
    def _log(self, rec: CorrectionRecord) -> None:
        self.writer.write(rec)
        if not self.config.keep_images:
            rec.images = {}  # written (or not asked for): drop them, so that records stay small
        self.records.append(rec)

    def release(self) -> None:
        """Close what the hook owns (its record writer, its twin env), not the env it wraps."""
        self.writer.close()
        self.twin.close()

    def close(self):
        self.release()
        return super().close()


