"""What the hook sees: every frame it renders, through the sensing model and, when the frames are
imperfect, repaired, with a measure of how far to trust them.

With ``CorrectionConfig(sensing=SensingConfig(mode="realistic"))`` (the evaluation's
``--sensing realistic``) each frame the hook renders (the grasp frame, o_t(g)-W, the earlier
frames of the whole view, the second look) goes through :class:`~ms_graspcorrect.sensing.Sensor`,
seeded per episode from the reset's seed so that conditions stay paired; the env's own
observations, and so the policy, are never touched. Then, under ``perception.repair``
(:class:`~ms_graspcorrect.perception_repair.PerceptionConfig`), each frame is repaired before any
stage uses it, and :meth:`HookEyes.confidence` measures how much of the target it saw.
"""

from __future__ import annotations

from ms_graspcorrect.cameras import CameraFrame
from ms_graspcorrect.perception_repair import PerceptionConfig, repair_frame, target_confidence
from ms_graspcorrect.sensing import SensingConfig, Sensor, ground_segmentation_ids

from .twin_env import frame_steps_back, pre_grasp_frame
from .wide_view import look_back


class HookEyes:
    """The hook's camera: ``reset`` at each episode, then ``see(frame)`` on every frame it renders."""

    def __init__(self, sensing: SensingConfig, perception: PerceptionConfig):
        self.sensing, self.perception = sensing, perception
        self.repairs = perception.active(sensing.mode)
        self._sensor: Sensor | None = None
        self._keep, self._ground = (), ()
        self.looks: dict[int, int] = {}  # env -> frames the last grasp moment took (:meth:`between_jaws`)

    @property
    def exact(self) -> bool:
        """Frames pass untouched (the simulator's exact depth and segmentation, nothing repaired)."""
        return self.sensing.mode == "exact" and not self.repairs

    def reset(self, env, seed, episode: int) -> None:
        """Start an episode: the sensor's noise is drawn from the reset's ``seed`` (an int) or, for an
        unseeded reset, from the hook's episode count."""
        if self.exact:
            return
        from ms_graspcorrect.grasp_moment import robot_segmentation_ids

        # ids can change when the scene is rebuilt (reconfigure): read them every episode
        self._keep, self._ground = tuple(robot_segmentation_ids(env)), tuple(ground_segmentation_ids(env))
        self._sensor = Sensor(self.sensing, self._keep, self._ground)
        seed = seed[0] if isinstance(seed, (list, tuple)) and len(seed) == 1 else seed
        self._sensor.reset(int(seed) if isinstance(seed, int) and seed >= 0 else episode)

    def see(self, frame: CameraFrame | None, aside: bool = False, again: bool = False) -> CameraFrame | None:
        """``frame`` as the hook sees it (``frame`` itself when exact; ``None`` stays ``None``);
        ``aside``, ``again``: its noise from one of the sensor's side streams
        (:meth:`~ms_graspcorrect.sensing.Sensor.see`)."""
        if frame is None or self.exact:
            return frame
        if self._sensor is None:
            raise RuntimeError("HookEyes.see before reset: the sensor is seeded per episode")
        frame = self._sensor.see(frame, aside=aside, again=again)
        return repair_frame(frame, self._keep, self.perception, self._ground) if self.repairs else frame

    def between_jaws(self, trigger, env, shot: CameraFrame, seen: CameraFrame, b: int) -> tuple[CameraFrame, dict]:
        """(the grasp frame as seen, movable id -> pixels between env ``b``'s jaws on it):
        ``trigger``'s :meth:`~.trigger.GraspTrigger.between_jaws` on ``seen`` (``shot`` as this
        camera saw it). Under imperfect sensing, where the segmenter shows nothing between the jaws,
        on up to ``perception.retries`` of the camera's next frames at the same pose (``shot``
        through the sensor's ``again`` stream): a text-prompted segmenter misses a whole object on
        a frame now and then, and the jaws would close before the next step's frame (on InsertPeg-v2
        seed 9004 they pass the trigger's ``open_above`` within one step, and no correction ever
        started). How many frames it took is in ``looks[b]`` (the record's
        ``perception.trigger_looks``)."""
        between = trigger.between_jaws(env, seen, b)
        self.looks[b] = 1
        while not between and self.sensing.mode != "exact" and self.looks[b] <= self.perception.retries:
            seen, self.looks[b] = self.see(shot, again=True), self.looks[b] + 1
            between = trigger.between_jaws(env, seen, b)
        return seen, between

    def pre_grasp(self, env, snapshots, twin, b: int, shadow: bool, target_id: int) -> tuple[int, tuple, dict | None]:
        """(steps back, (frame, tcp, how it was rendered), confidence) of o_t(g)-W as seen, or of the
        first of up to ``perception.retries`` earlier frames that shows the target well enough
        (:meth:`first_trusted`; :func:`~.twin_env.pre_grasp_frame` renders each)."""
        w = snapshots.window_steps
        shots = (pre_grasp_frame(env, snapshots, twin, b, shadow, snapshots.steps_back(w + k))
                 for k in range(self.perception.retries + 1) if snapshots.steps_back(w + k) is not None)
        k, shot, conf = self.first_trusted(shots, target_id)
        if conf is not None:
            conf["trigger_looks"] = self.looks.get(b, 1)
        return w + k, shot, conf

    def second_view_keeps(self, env, snapshots, twin, b: int, shadow: bool, rec, gate) -> bool:
        """Under imperfect sensing, before a correction: ``gate`` (the hook's gate alone on one frame:
        its choice where it keeps the policy's grasp, else ``None``) on the frame before the
        pre-grasp one (``rec.pre_frame_steps`` + 1), through its own noise. Where it keeps the
        policy's grasp the two views disagree (``rec.perception["second_view"]``: ``keeps`` or
        ``agrees``); with ``perception.second_view == "keep"`` a verdict the camera cannot settle
        then leaves the grasp to the policy (``True``), by default the correction goes ahead. Never
        on exact frames (``False``, nothing rendered)."""
        if not self.repairs:
            return False
        shot = frame_steps_back(env, snapshots, twin, b, shadow, rec.pre_frame_steps + 1)
        keeps = shot is not None and gate(self.see(shot)) is not None
        rec.perception["second_view"] = "keeps" if keeps else "agrees"
        if keeps and self.perception.second_view == "keep":
            rec.reason = f"perception-uncertain: a second view keeps the policy's grasp ({rec.reason})"
            return True
        return False

    def whole_view(self, env, snapshots, twin, b: int, shadow: bool, w: int, target_id: int, tcp, model,
                   min_pixels: int, stability) -> tuple:
        """(the object's frame, steps before t(g) of the earlier frame it came from or ``None``) for
        a grasp scored on ``model`` (o_t(g)-W, ``w`` steps back): :func:`~.wide_view.look_back` on
        the earlier frames as this camera sees them, the frames it votes on or pools with through
        the sensor's side stream."""
        from ms_graspcorrect.grasp_moment import robot_segmentation_ids

        def see(k: int, aside: bool = False):
            return self.see(frame_steps_back(env, snapshots, twin, b, shadow, w + k), aside=aside)

        frame, k = look_back(see, target_id, robot_segmentation_ids(env), tcp, model, min_pixels=min_pixels,
                             stability=stability, extra=lambda k: see(k, aside=True))
        return frame, (None if k is None else w + k)

    def first_trusted(self, shots, target_id: int) -> tuple[int, tuple, dict | None]:
        """(k, shot, confidence) of the first of ``shots`` (an iterable of ``(frame, ...)`` tuples,
        rendered as it is drawn: o_t(g)-W, then earlier frames) whose frame, seen (:meth:`see`),
        shows the target well enough (``trusted``), its frame replaced by the seen one. Exact frames
        need no trust: the first shot. When none is trusted, the best one, with ``tried``: how many
        frames were looked at (a segmenter that misses the target on one frame often finds it on
        the next)."""
        best = None
        for k, shot in enumerate(shots):
            seen = (self.see(shot[0]), *shot[1:])
            conf = self.confidence(seen[0], target_id)
            if conf is None:
                return k, seen, None
            conf["tried"] = k + 1
            if conf["trusted"]:
                return k, seen, conf
            if best is None or conf["confidence"] > best[2]["confidence"]:
                best = (k, seen, conf)
        if best is None:
            raise RuntimeError("no pre-grasp frame to look at: the snapshot ring is empty")
        best[2]["tried"] = k + 1
        return best

    def confidence(self, frame: CameraFrame, target_id: int) -> dict | None:
        """:func:`~ms_graspcorrect.perception_repair.target_confidence` of the target on a frame
        :meth:`see` gave, with ``trusted`` (at least ``perception.min_confidence``); ``None`` when
        frames are not repaired (nothing to measure)."""
        if not self.repairs:
            return None
        out = target_confidence(frame, target_id)
        out["trusted"] = out["confidence"] >= self.perception.min_confidence
        return out
