"""The hook's settings: :class:`CorrectionConfig`, one tree of sub-configs."""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields, replace

from ms_graspcorrect.cameras import PRE_GRASP_WINDOW
from ms_graspcorrect.detection.detector import DetectionConfig
from ms_graspcorrect.goal import GoalConfig
from ms_graspcorrect.perception_repair import PerceptionConfig
from ms_graspcorrect.sensing import SensingConfig

from .grasp_choice import ChoiceConfig
from .stability import StabilityConfig
from .trigger import TriggerConfig

SNAPSHOTS = ("physx", "full", "robot")
STRATEGIES = ("gated", "minimal", "proposal")


@dataclass(frozen=True)
class ExecutionConfig:
    """How far a correction may go and how the re-grasp moves.

    Attributes:
        max_shift: a corrected TCP further than this (m) from the policy's is refused.
        max_turn_deg: a corrected TCP turned further than this about any axis is refused.
        min_shift, min_turn_deg: a corrected TCP closer than both of these to the policy's is not
            worth a re-grasp: the policy's grasp is kept, as ``already-stable`` (the gate's
            special case for grasps the model would nudge by less).
        back_off: how far (m) the open hand rises along the approach axis before re-approaching.
        release_steps: control steps the hand holds there, open, before it moves on: where the
            policy's fingers pressed on the object (a finger on a mug's rim tilts it 9-13 deg), the
            object rocks back before the re-grasp.
        look_again: once backed off, render the hand camera again and carry the corrected grasp
            along with the object if it moved since o_t(g)-W (the policy's own approach pushes
            some objects 7-80 mm before its jaws close), by more than ``look_again_shift`` (m) or
            ``look_again_turn_deg``; only when both views show the whole object (or its rim).
        max_rise: keep the policy's grasp when the object's top rose more than this (m) between
            o_t(g)-W and o_t(g) (:func:`.tipping.object_rise`: a jaw on a rim tipped it up,
            and letting go would drop it); ``None``: never.
        max_tip_deg: keep it too when the plane the object's top rests in (a cup's rim) tilted more
            than this (deg) further between the two while its top rose more than ``min_tip_rise``
            (m) (:func:`.tipping.tipped`: past about 25 deg a tipped cup's top stops rising, and
            StackCups-v2's cups tipped 35-44 deg fell when the hook let go); ``None``: never.
        descend_steps, settle_steps, close_steps: control steps of the final descent, of holding
            still before closing, and of closing.
    """

    max_shift: float = 0.06
    max_turn_deg: float = 60.0
    min_shift: float = 0.005
    min_turn_deg: float = 5.0
    back_off: float = 0.05
    release_steps: int = 5
    look_again: bool = True
    look_again_shift: float = 0.002
    look_again_turn_deg: float = 3.0
    max_rise: float | None = 0.012
    max_tip_deg: float | None = 30.0
    min_tip_rise: float = 0.004
    descend_steps: int = 10
    settle_steps: int = 3
    close_steps: int = 8

    def __post_init__(self):
        if self.max_shift <= 0 or self.max_turn_deg <= 0:
            raise ValueError("max_shift and max_turn_deg must be > 0")
        if not (0 <= self.min_shift < self.max_shift and 0 <= self.min_turn_deg < self.max_turn_deg):
            raise ValueError("need 0 <= min_shift < max_shift and 0 <= min_turn_deg < max_turn_deg")


@dataclass(frozen=True)
class CorrectionConfig:
    """How the hook triggers, decides, bounds and executes a correction: one tree.

    The sub-configs, each reachable from Python and from the CLIs (``--hook.choice.margin 0.5``):
    ``trigger`` (:class:`~.trigger.TriggerConfig`: when a grasp moment fires), ``choice``
    (:class:`~.grasp_choice.ChoiceConfig`: the gate's and the search's margins and grid),
    ``stability`` (:class:`~.stability.StabilityConfig`: the hand and friction the stability
    model assumes), ``detection`` (:class:`~ms_graspcorrect.detection.detector.DetectionConfig`:
    the iterative VQA), ``goal`` (:class:`~ms_graspcorrect.goal.GoalConfig`: the goal image) and
    ``execution`` (:class:`ExecutionConfig`: the bounds and the re-grasp's motion), ``sensing``
    (:class:`~ms_graspcorrect.sensing.SensingConfig`: exact frames, or a modelled depth camera and
    segmenter, applied to what the hook sees only) and ``perception``
    (:class:`~ms_graspcorrect.perception_repair.PerceptionConfig`: repairing imperfect frames, and
    keeping the policy's grasp when they are too poor to judge).

    The flat keywords of earlier versions still work and land in their sub-config
    (``CorrectionConfig(back_off=0.06)`` is ``CorrectionConfig(execution=ExecutionConfig(back_off=0.06))``;
    :data:`FLAT`), and read back the same way (``config.back_off``).

    Attributes:
        strategy: ``gated`` (default): keep a stable policy grasp that the prior accepts (the
            gate, :mod:`.grasp_choice`); a grasp it rejects goes to the route's grasp (the
            detector's contacts) when that is stable and lands well inside the prior (with the
            search's margins), else to the nearest stable grasp; ``minimal``: the same gate, and
            a rejected grasp always goes to the nearest stable grasp; ``proposal``: always go to
            the route's grasp (the first round's behaviour, for comparison).
        grasp_prior: the task's grasp prior (:mod:`.grasp_prior`): ``"auto"`` (default: the
            packaged prior of the env's task, if there is one), a JSON path, a ``GraspPrior`` or
            ``None`` (the stability model alone).
        route: ``geometric`` (default; no weights), ``gcbc`` or ``oracle``.
        checkpoint: GCBC checkpoint path for ``route="gcbc"`` (default: the shipped
            ``ms_graspcorrect/weights/gcbc_cpu.pt``, docs/gcbc.md).
        gcbc_override_mm: with ``route="gcbc"``, also re-grasp a grasp the gate keeps as stable
            when GCBC's grasp lies at least this far (mm) from it and is itself stable and inside
            the prior (:func:`.grasp_choice.route_override`); ``None`` (default): the gate decides.
        grasp_depth: for the geometric route, ``contacts`` (default: the detector's depth) or
            ``policy`` (keep the policy's depth along the approach axis when within 1 cm of the
            contacts').
        detect: when the policy's grasp is corrected, also run the detection stage and score its
            contacts as one more candidate: ``"auto"`` (default) with a VLM selector (whose
            stable, accepted contacts then win: they carry the instruction's intent) or a route
            that needs the goal image (GCBC); ``"always"``; ``"never"``. The ``proposal``
            strategy always detects. With the offline selector the minimal search already
            scores the grasps it would propose, so ``auto`` detects only when the search found
            no stable grasp nearby; the proposal then needs only be stable and accepted.
        blocking: run the whole correction inside the ``step`` call that triggered it (sub-steps
            of the env) and return the observation after the re-grasp; any policy loop then works
            unchanged. Otherwise the correction takes the next steps and ``correcting`` is true.
        window: W, steps between the pre-grasp frame and t(g) (the paper: 10).
        whole_view: when the target is cut off on o_t(g)-W (past the image's border, behind a
            finger), fit the object's frame (centre, axes, polarity) on the nearest earlier frame,
            up to 30 steps further back, that sees it whole (:mod:`.wide_view`), so that the
            grasp prior's offsets can be checked; ``False``: only on o_t(g)-W.
        stage_budget_s: a correction whose stages took longer (local compute and VLM time
            together) is abandoned.
        snapshot: what the ring keeps each step for the pre-grasp frame. ``physx`` (default): the
            CPU physics system's packed state (``PhysxCpuSystem.pack``, a few us a step), the whole
            scene exactly; on the GPU backend, which cannot pack, it falls back to ``full``.
            ``full``: ManiSkill's ``get_state_dict``. ``robot``: the joint positions only; o_t(g)-W
            is then rendered with the arm where it was and the objects where they are at t(g).
        pre_frame: how o_t(g)-W is rendered. ``shadow`` (default): in a twin of the env made from
            its spec and reset with the episode's seed (:mod:`.twin_env`), so the real simulator is
            never rewound and a kept grasp is the policy's bit for bit; where there is no twin (no
            spec, num_envs > 1, ``robot`` snapshots, an unseeded reset) it falls back to
            ``restore``: rewind the env to the snapshot, render, and unpack the present state
            again (not exact: PhysX's contact caches are not in a snapshot).
        compose_goal: compose the goal image even when the route does not need it (for the record;
            in the ``minimal`` correction, for the chosen grasp's contacts).
        keep_from_grasp_frame: first run the gate on o_t(g), before any state is restored; a grasp
            it keeps is kept without touching the simulator (experimental, off by default).
        keep_images: keep each record's stage images in ``records`` after they were written (by
            default they are dropped once logged, so that a long run's memory stays flat).
        max_records: how many of the latest records the hook keeps in ``records`` (a bounded
            deque: older ones are dropped; they are in corrections.jsonl when ``log_dir`` is
            set). ``None`` keeps every record of the wrapper's life; 0 keeps none.
        max_corrections: how many grasps per env and episode the hook handles, one correction at
            most each (it re-arms when the jaws open again). ``None`` (default): as many as the
            task has grasps (its ``grasps_needed`` at reset, e.g. PlaceCups-v2's 1-3 mugs; 1 for
            a single-grasp task).
        log_dir: write corrections.jsonl and the stage images here (about 2.5 MB of PNGs a
            record: the two frames, the detector's eight annotated rounds and the goal image;
            measured on StackBlocks-v1, docs/reliability.md).
        max_log_mb: bound the images under ``log_dir`` to this many MB: the oldest records'
            images are deleted first, their rows in corrections.jsonl are kept. ``None``: no bound.
        rerun_path: also write a rerun recording (.rrd) here.
    """

    trigger: TriggerConfig = field(default_factory=TriggerConfig)
    choice: ChoiceConfig = field(default_factory=ChoiceConfig)
    stability: StabilityConfig = field(default_factory=StabilityConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    goal: GoalConfig = field(default_factory=GoalConfig)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    strategy: str = "gated"
    grasp_prior: object = "auto"
    route: str = "geometric"
    checkpoint: str | None = None
    gcbc_override_mm: float | None = None
    grasp_depth: str = "contacts"
    detect: str = "auto"
    blocking: bool = False
    window: int = PRE_GRASP_WINDOW
    whole_view: bool = True
    stage_budget_s: float = 60.0
    snapshot: str = "physx"
    pre_frame: str = "shadow"
    compose_goal: bool = True
    keep_images: bool = False
    keep_from_grasp_frame: bool = False
    max_records: int | None = 100
    max_corrections: int | None = None
    log_dir: str | None = None
    max_log_mb: float | None = None
    rerun_path: str | None = None

    def __post_init__(self):
        if self.window < 1:
            raise ValueError(f"window must be >= 1; got {self.window}")
        if self.snapshot not in SNAPSHOTS:
            raise ValueError(f"snapshot must be one of {', '.join(SNAPSHOTS)}; got {self.snapshot!r}")
        if self.pre_frame not in ("shadow", "restore"):
            raise ValueError(f"pre_frame must be 'shadow' or 'restore'; got {self.pre_frame!r}")
        if self.detect not in ("auto", "always", "never"):
            raise ValueError(f"detect must be 'auto', 'always' or 'never'; got {self.detect!r}")
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {', '.join(STRATEGIES)}; got {self.strategy!r}")
        if self.gcbc_override_mm is not None and self.gcbc_override_mm <= 0:
            raise ValueError(f"gcbc_override_mm must be > 0 or None; got {self.gcbc_override_mm}")
        if self.max_corrections is not None and self.max_corrections < 0:
            raise ValueError(f"max_corrections must be >= 0 or None; got {self.max_corrections}")
        if self.max_log_mb is not None and not self.max_log_mb > 0:
            raise ValueError(f"max_log_mb must be > 0 or None; got {self.max_log_mb}")
        if self.stage_budget_s <= 0:
            raise ValueError(f"stage_budget_s must be > 0; got {self.stage_budget_s}")
        if not 0 <= self.choice.fitness_margin <= 1:
            raise ValueError(f"fitness_margin must be between 0 and 1; got {self.choice.fitness_margin}")


#: The sub-configs of :class:`CorrectionConfig`'s tree (its fields with a config as default).
SUBCONFIGS = tuple(f.name for f in fields(CorrectionConfig) if f.default_factory is not MISSING)
#: The flat keywords of earlier versions and the sub-config each now lives in.
FLAT = {**dict.fromkeys(("close_below", "open_above", "min_pixels"), "trigger"), "fitness_margin": "choice",
        **dict.fromkeys(("max_shift", "max_turn_deg", "min_shift", "min_turn_deg", "back_off", "release_steps",
                         "look_again", "look_again_shift", "look_again_turn_deg", "max_rise", "descend_steps",
                         "settle_steps", "close_steps"), "execution")}
_init_tree = CorrectionConfig.__init__


def _init_with_flat_keywords(self, *args, **kwargs):
    if "correction" in kwargs:  # the strategy's name of earlier versions
        if "strategy" in kwargs:
            raise TypeError("give strategy= or its old name correction=, not both")
        kwargs["strategy"] = kwargs.pop("correction")
    moved: dict[str, dict] = {}
    for name in [k for k in kwargs if k in FLAT]:
        moved.setdefault(FLAT[name], {})[name] = kwargs.pop(name)
    for group, values in moved.items():
        base = kwargs.get(group) or CorrectionConfig.__dataclass_fields__[group].default_factory()
        kwargs[group] = replace(base, **values)
    _init_tree(self, *args, **kwargs)


CorrectionConfig.__init__ = _init_with_flat_keywords
CorrectionConfig.correction = property(lambda self: self.strategy, doc="``strategy`` (read-only: the name of earlier versions)")
for _name, _group in FLAT.items():
    setattr(CorrectionConfig, _name, property(lambda self, g=_group, n=_name: getattr(getattr(self, g), n),
                                              doc=f"``{_group}.{_name}`` (read-only: the flat name of earlier versions)"))
