"""Keep or correct, and if correct, the smallest correction: the gate and the minimal grasp.

:func:`choose_grasp` first scores the policy's own grasp (its TCP at t(g), as the jaws' rays on
the object of the pre-grasp view) with the stability model (:mod:`.stability`) and, when there is
one, the task's grasp prior (:mod:`.grasp_prior`). A stable grasp that the prior accepts is kept
(``policy-grasp-stable``).

Otherwise it searches grasps near the policy's: turns about the approach axis (a 10 deg grid up
to 40 deg, plus the exact turns, up to 50 deg, that square the jaws with the object's axes or put
them at the prior's yaw), times shifts in the hand's plane (a 7.5 mm grid 30 mm each way, and a
2.5 mm grid 5 mm each way around where the prior aims, however far), refined on a 2.5 mm grid
around the three best.
A candidate must pass with a margin: the friction coefficient times ``margin`` (0.6: a 35 deg
cone), the patch's shortfall times ``margin``, and the prior's tolerances times ``prior_margin``
(0.15: a correction the prior asked for lands near the demonstrations' median). Among those it
takes the nearest to the policy's grasp, by

    cost = |shift across the closing line| / 5 mm + |shift along it| / 15 mm + |turn| / 10 deg

so a correction moves the grasp where it matters least: along the closing axis (the closing
jaws centre the object that way anyway) before across it, and by a small turn before a large one.
A correction also grasps at least as deep as the detector does (12 mm below the object's top,
15 mm above the support at least): a policy's grasp held 6-9 mm down a cup's rim counts as
stable when kept, but a re-grasp that shallow slipped off (development seeds). Proposals from elsewhere (the
detector's contacts, a GCBC action) are scored the same way and compete on the same cost, or,
with ``prefer_proposal`` (a VLM chose them), win whenever they are stable and accepted; when the
search found nothing, a proposal need only pass without the margins.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .grasp_prior import GraspPrior, ObjectFrame, bearing, grasp_features, side_gap
from .stability import ObjectModel, StabilityConfig, assess
from .success_model import inputs


@dataclass(frozen=True)
class ChoiceConfig:
    reach: float = 0.03  # m, the search's reach in the hand's plane, each way
    coarse_step: float = 0.0075
    fine_step: float = 0.0025
    yaw_reach_deg: float = 40.0
    yaw_step_deg: float = 10.0
    across_scale: float = 0.005  # m per unit of cost
    along_scale: float = 0.015
    turn_scale_deg: float = 10.0
    regrasp_depth: float = 0.012  # below the object's top: a correction grasps at least this deep
    min_contact_height: float = 0.015
    margin: float = 0.6  # a corrected grasp must pass with the cone's and the patch's tolerances times this
    prior_margin: float = 0.15  # ... and the prior's tolerances times this: near where the task's grasps lie
    align_reach_deg: float = 50.0  # the exact squaring turns are tried up to this far
    #: With a success model (:mod:`.success_model`): a stable policy grasp is kept unless its
    #: predicted success lies more than this below the best its view allows (at the task's grasp)...
    fitness_margin: float = 0.3
    #: ... and a correction's grasp must be predicted within this of the best.
    target_slack: float = 0.1


@dataclass
class GraspChoice:
    keep: bool
    reason: str
    pose: np.ndarray | None = None  # (4, 4) world, when not kept
    policy: dict = field(default_factory=dict)  # the policy grasp's assessment and prior verdict
    chosen: dict = field(default_factory=dict)  # the chosen grasp's assessment, cost, source
    candidates: int = 0
    frame: ObjectFrame | None = None  # the object's frame the choice was made in


def rotate_about_approach(pose: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """(K, 4, 4): ``pose`` turned about its own approach (z) axis by each angle."""
    a = np.radians(np.asarray(deg, dtype=np.float64))
    rz = np.zeros((len(a), 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a), 1
    out = np.repeat(pose[None], len(a), 0)
    out[:, :3, :3] = pose[:3, :3] @ rz
    return out


def _cost(policy: np.ndarray, poses: np.ndarray, c: ChoiceConfig) -> np.ndarray:
    d = poses[:, :3, 3] - policy[:3, 3]
    across, along = np.abs(d @ policy[:3, 0]), np.abs(d @ policy[:3, 1])
    cos = np.clip((np.einsum("kij,ij->k", poses[:, :3, :3], policy[:3, :3]) - 1) / 2, -1, 1)
    turn = np.degrees(np.arccos(cos))
    return across / c.across_scale + along / c.along_scale + turn / c.turn_scale_deg


def _verdict(model, frame, prior, poses, half_span, sc, margin: float = 1.0, prior_margin: float = 1.0,
             slack: float | None = None, base_yaw: float = 0.0):
    """Stability, prior and task-fitness verdicts. ``margin < 1`` tightens the friction cone and
    the patch, ``prior_margin < 1`` the prior's tolerances (for a correction's target: well inside,
    not on the edge). With the prior's success model, a grasp must also be predicted to succeed
    within ``slack`` of the best its view allows. ``base_yaw``: the robot base's world yaw (rad),
    for the side of the object a grasp is on. Returns (assessment, prior_ok, ok, p, best)."""
    if margin != 1.0:
        sc = replace(sc, friction=sc.friction * margin, min_patch=1 - (1 - sc.min_patch) * margin,
                     round_face_deg=sc.round_face_deg * margin)
    a = assess(model, poses, half_span, sc, round_object=frame.period_deg is None)
    ok = a.stable.copy()
    prior_ok = np.ones(len(poses), bool)
    p = best = np.full(len(poses), np.nan)
    if prior is not None:
        feats = grasp_features(frame, model, poses, base_yaw)
        success = prior.success_model
        # A correction's target (prior_margin < 1) lies near where the success model peaks, else
        # near where the demonstrations' grasps closed, else near the medians.
        aim, window = (prior.target_aim(), prior.target_window()) if prior_margin < 1 else (None, None)
        prior_ok = prior.accepts(feats, frame, model.complete, scale=prior_margin, aim=aim, window=window)
        ok &= prior_ok
        if success is not None and slack is not None:
            x = inputs(feats, model.complete or frame.measurable)
            p, best = success.probability(x), success.best_given(x)
            ok &= p >= best - slack
    return a, prior_ok, ok, p, best


def choose_grasp(model: ObjectModel, policy_tcp: np.ndarray, half_span: float, prior: GraspPrior | None = None,
                 proposals=None, prefer_proposal: bool = False,
                 stability: StabilityConfig | None = None, config: ChoiceConfig | None = None,
                 frame: ObjectFrame | None = None, base_yaw: float = 0.0, target: str | None = None,
                 known_size: bool = False) -> GraspChoice:
    """Keep the policy's grasp or pick the nearest stable one (see the module docstring).

    ``proposals``: a list of (source, (4, 4) pose[, intent]), or a callable
    ``proposals(nothing_found)`` returning one, called only when the policy's grasp is not kept (so that a detection stage
    runs only then); ``nothing_found`` tells it that the search found no stable grasp nearby, and
    a proposal then needs only pass without the margins. A preferred proposal with ``intent`` (a
    VLM's contacts, which carry the instruction's intent) passes without the margins too; one
    without (the offline detector's) must land well inside the prior, like the minimal grasp.

    ``frame``: the object's frame, when it comes from another view than ``model``'s (an earlier
    frame that saw the whole object, :mod:`.wide_view`); by default it is fitted on ``model``.
    ``base_yaw``: the robot base's world yaw (rad): a correction's target keeps to the side of the
    object the task's grasps close on, where the prior knows one (:mod:`.grasp_prior`, ``side``).
    ``target``: the object's name; one the prior lists as having no axes of its own
    (``GraspPrior.no_axes``) has its frame's axes taken as unknown, its yaw not judged.
    ``known_size`` (imperfect sensing): the policy's grasp is judged on an outline smaller than the
    object's size in the prior (``GraspPrior.sizes``) taken at that size (:meth:`.GraspPrior.sized`),
    the benefit of the doubt a shrunken outline owes it; a correction's targets are planned on the
    outline as seen (inside what is seen)."""
    c, sc = config or ChoiceConfig(), stability or StabilityConfig()
    frame = frame if frame is not None else ObjectFrame.from_model(model)
    if prior is not None and target is not None and target in prior.no_axes:
        frame = replace(frame, axes_known=False)
    judged = prior.sized(frame, target) if prior is not None and known_size else frame
    policy_tcp = np.asarray(policy_tcp, dtype=np.float64)
    a, prior_ok, ok, p, best = _verdict(model, judged, prior, policy_tcp[None], half_span, sc, slack=c.fitness_margin,
                                        base_yaw=base_yaw)
    feats = {k: round(float(v[0]), 4) for k, v in grasp_features(judged, model, policy_tcp[None], base_yaw).items()}
    policy = dict(a.summary(0), prior_ok=bool(prior_ok[0]), features=feats,
                  object=dict(extents_mm=(frame.extents * 1000).round(1).tolist(), period_deg=frame.period_deg,
                              polarity=frame.polarity, complete=model.complete, rim_fit=frame.circle,
                              whole_frame=frame.whole, ends=list(frame.ends), axes_known=frame.axes_known,
                              views=frame.views, size_scale=judged.scale))
    if np.isfinite(p[0]):
        policy.update(predicted_success=round(float(p[0]), 3), predicted_best=round(float(best[0]), 3))
    if ok[0]:
        return GraspChoice(True, "policy-grasp-stable", policy=policy)
    why = a.reason[0] or ("outside the task's grasp prior" if not prior_ok[0] else
                          f"unlikely to succeed from there (predicted {p[0]:.2f}, {best[0]:.2f} at the task's grasp)")
    success = prior.success_model if prior is not None else None
    # With a success model the target lies near its peak and is predicted to succeed nearly as well.
    aim_margin, slack = c.prior_margin, (c.target_slack if success is not None else None)
    if prior is not None and not _places_grasps(model, frame, prior):
        # The view tells nothing of where along the object a grasp lies (a long object cut off at
        # both ends): as without a prior, a proposal (the middle of what is seen) must beat the
        # nearest stable grasp on cost (a peg's re-grasp went 4 cm, to its middle, and failed).
        prefer_proposal = False

    base = policy_tcp.copy()
    top = float(np.percentile(model.points[:, 2], 95))
    base[2, 3] = min(base[2, 3], max(top - c.regrasp_depth, sc.support_z + c.min_contact_height))
    yaws = np.arange(-c.yaw_reach_deg, c.yaw_reach_deg + 1e-6, c.yaw_step_deg)
    yaws = np.unique(np.r_[yaws, _aligning_turns(frame, model, policy_tcp, prior, c.align_reach_deg)])
    coarse = np.arange(-c.reach, c.reach + 1e-9, c.coarse_step)
    turned = rotate_about_approach(base, yaws)
    cands = _shifted(turned, coarse)
    aimed = None if prior is None else _at_prior(turned, frame, model, prior, base_yaw)
    if aimed is not None:  # also where the prior says, however far, on the fine grid around it
        cands = np.concatenate([cands, _shifted(aimed, np.arange(-2, 3) * c.fine_step)])
    av, _, okv, *_ = _verdict(model, frame, prior, cands, half_span, sc, c.margin, aim_margin, slack, base_yaw)
    cost = _cost(policy_tcp, cands, c)
    best = None
    if okv.any():
        # Refine around the three cheapest coarse grasps on the fine grid.
        order = np.argsort(np.where(okv, cost, np.inf))[:3]
        fine = np.arange(-c.coarse_step, c.coarse_step + 1e-9, c.fine_step)
        refined = np.concatenate([_shifted(cands[i][None], fine) for i in order if okv[i]])
        ar, _, okr, *_ = _verdict(model, frame, prior, refined, half_span, sc, c.margin, aim_margin, slack, base_yaw)
        costr = np.where(okr, _cost(policy_tcp, refined, c), np.inf)
        k = int(np.argmin(costr))
        if np.isfinite(costr[k]):
            best = ("minimal", refined[k], float(costr[k]), ar.summary(k))
    n_cands = len(cands) + (len(refined) if best else 0)

    if callable(proposals):
        proposals = proposals(best is None)
    for name, pose, *intent in proposals or []:
        pose = np.asarray(pose, dtype=np.float64)
        # With nothing found nearby, a proposal need only be stable and accepted (no margin).
        strict = best is not None and not (prefer_proposal and intent and intent[0])
        margins = (c.margin, aim_margin, slack) if strict else (1.0, 1.0, None if success is None else c.fitness_margin)
        ap, _, okp, *_ = _verdict(model, frame, prior, pose[None], half_span, sc, *margins, base_yaw=base_yaw)
        n_cands += 1
        if not okp[0]:
            continue
        pc = float(_cost(policy_tcp, pose[None], c)[0])
        if prefer_proposal or best is None or pc < best[2]:
            best = (name, pose, pc, ap.summary(0))
            if prefer_proposal:
                break
    if best is None:
        return GraspChoice(True, f"no-stable-grasp-found (policy grasp: {why})", policy=policy, candidates=n_cands)
    name, pose, cost_, summ = best
    return GraspChoice(False, f"policy grasp {why}", pose=pose, policy=policy,
                       chosen=dict(summ, source=name, cost=round(cost_, 2)), candidates=n_cands, frame=frame)


def route_override(model: ObjectModel, policy_tcp: np.ndarray, half_span: float, prior: GraspPrior | None,
                   pose: np.ndarray, min_shift: float, source: str = "gcbc",
                   stability: StabilityConfig | None = None, config: ChoiceConfig | None = None,
                   base_yaw: float = 0.0) -> GraspChoice | None:
    """A grasp the gate kept, re-grasped at a learned route's pose: the :class:`GraspChoice` of
    ``pose`` when it lies at least ``min_shift`` (m) from the policy's grasp and passes the
    stability check and the prior with the correction's margins; else ``None`` (keep).

    For a route that knows the task's grasp (GCBC trained on its pairs): the gate only asks
    whether a grasp holds, not whether it is where the task needs it (docs/gcbc.md)."""
    c, sc = config or ChoiceConfig(), stability or StabilityConfig()
    pose = np.asarray(pose, dtype=np.float64)
    shift = float(np.linalg.norm(pose[:3, 3] - np.asarray(policy_tcp, dtype=np.float64)[:3, 3]))
    if shift < min_shift:
        return None
    frame = ObjectFrame.from_model(model)
    a, _, ok, *_ = _verdict(model, frame, prior, pose[None], half_span, sc, c.margin, c.prior_margin, base_yaw=base_yaw)
    if not ok[0]:
        return None
    cost_ = float(_cost(np.asarray(policy_tcp, dtype=np.float64), pose[None], c)[0])
    return GraspChoice(False, f"{source}-override: its grasp is {1000 * shift:.0f} mm away and stable", pose=pose,
                       chosen=dict(a.summary(0), source=source, cost=round(cost_, 2)), candidates=1, frame=frame)


def choose_on_frame(frame, target_id: int, robot_ids: np.ndarray, tcp: np.ndarray, half_span: float,
                    prior: GraspPrior | None, min_pixels: int = 12, stability: StabilityConfig | None = None,
                    config: ChoiceConfig | None = None, base_yaw: float = 0.0, name: str | None = None) -> GraspChoice | None:
    """:func:`choose_grasp` (the search alone: no proposals) on the target as one camera frame
    shows it; ``None`` when its mask holds fewer than ``min_pixels``."""
    from ms_graspcorrect.detection.geometry import ObjectView

    mask = frame.segmentation[0] == target_id
    if int(mask.sum()) < min_pixels:
        return None
    model = ObjectModel.before_grasp(ObjectView.from_frame(frame, mask), frame.segmentation[0], robot_ids, tcp, stability)
    return choose_grasp(model, tcp, half_span, prior, proposals=[], stability=stability, config=config,
                        base_yaw=base_yaw, target=name)


def gate_on_frame(frame, target_id: int, robot_ids: np.ndarray, tcp: np.ndarray, half_span: float,
                  prior: GraspPrior | None, min_pixels: int = 12, stability: StabilityConfig | None = None,
                  config: ChoiceConfig | None = None) -> GraspChoice | None:
    """The gate alone on one camera frame (e.g. o_t(g), with the open fingers around the object):
    the :class:`GraspChoice` when it keeps the policy's grasp as stable, else ``None``."""
    choice = choose_on_frame(frame, target_id, robot_ids, tcp, half_span, prior, min_pixels, stability, config)
    return choice if choice is not None and choice.keep and choice.reason == "policy-grasp-stable" else None


def _shifted(poses: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Each pose shifted on the grid ``offsets`` x ``offsets`` in its own x-y plane."""
    dx, dy = np.meshgrid(offsets, offsets, indexing="ij")
    dx, dy = dx.ravel(), dy.ravel()
    out = np.repeat(poses, len(dx), 0)
    shift = (poses[:, None, :3, 0] * dx[None, :, None] + poses[:, None, :3, 1] * dy[None, :, None]).reshape(-1, 3)
    out[:, :3, 3] += shift
    return out


def _places_grasps(model: ObjectModel, frame: ObjectFrame, prior: GraspPrior) -> bool:
    """Whether the prior can check where on the object a grasp lies in this view: offsets from a
    centre it sees (a whole view, a rim), or the distance from a long object's end it sees."""
    if model.complete or frame.measurable or frame.period_deg is None:
        return True
    ends = frame.polarity and frame.period_deg == 180.0
    return bool(ends and ((frame.ends[0] and "dark" in prior.ends) or (frame.ends[1] and "bright" in prior.ends)))


def _at_prior(poses: np.ndarray, frame: ObjectFrame, model: ObjectModel, prior: GraspPrior,
              base_yaw: float = 0.0) -> np.ndarray | None:
    """Each pose moved (in the hand's plane) to where the task's grasps lie
    (:meth:`.grasp_prior.GraspPrior.target_aim`: the success model's peak, else where the
    demonstrations' grasps closed, else the prior's median offsets from the object's centre); on a view that sees one end of a long object only, that far from the end
    along its axis, on the side of the object the task's grasps close on where the prior knows
    one, else on the side each pose is on. ``None`` where the view measures neither."""
    peak = prior.target_aim()
    y = poses[:, :2, 1] / np.maximum(np.linalg.norm(poses[:, :2, 1], axis=1, keepdims=True), 1e-9)
    x = np.stack([-y[:, 1], y[:, 0]], -1)
    out = poses.copy()
    if model.complete or frame.measurable:
        across, along = peak.get("across", prior.across[0]), peak.get("along", prior.along[0])
        # Unsigned offsets keep the side of the centre each pose is on: a policy that plans the
        # rest of its task from the grasp it believes expects the object on the side it grasped
        # (a ring's re-grasp on the far wall put its centre 42 mm from where the policy held it);
        # where the prior knows the side the task's grasps close on, on that side (a policy's
        # grasp near a ring's middle is on neither wall's side).
        rel = poses[:, :2, 3] - frame.center
        side_of = lambda v: np.where(v < 0, -1.0, 1.0)  # noqa: E731
        sign = np.sign(x @ frame.major + 1e-12) if (prior.signed and frame.polarity) else side_of((rel * x).sum(1))
        d = x * (across * frame.half_extent(x, model) * sign)[:, None]
        half = (along * frame.half_extent(y, model))[:, None] * y
        flip = side_of((rel * y).sum(1))
        if "side" in prior.target_window():  # the side the task's grasps close on, not the pose's
            a, b = (side_gap(bearing(v, base_yaw), peak["side"]) for v in (d + half, d - half))
            flip = np.where(a < b, 1.0, np.where(b < a, -1.0, flip))
        out[:, :2, 3] = frame.center + d + half * flip[:, None]
        return out
    for end, side in (("bright", 1), ("dark", 0)):
        want = peak.get(f"from_{end}", prior.ends.get(end, (np.nan,))[0])
        if not (frame.polarity and frame.ends[side] and np.isfinite(want)):
            continue
        # Along the long axis to ``want`` from the end; across it to the visible points' middle.
        t = frame.span[1] - want if end == "bright" else frame.span[0] + want
        minor = np.array([-frame.major[1], frame.major[0]])
        rel = poses[:, :2, 3] - frame.center
        out[:, :2, 3] += np.outer(t - rel @ frame.major, frame.major) - np.outer(rel @ minor, minor)
        return out
    return None


def _aligning_turns(frame: ObjectFrame, model: ObjectModel, tcp: np.ndarray, prior: GraspPrior | None,
                    reach: float) -> np.ndarray:
    """Turns about the approach that put the closing axis at the prior's yaw, or square with the
    object's axes (within ``reach``); none where the frame's axes are not the object's."""
    if frame.period_deg is None or not frame.axes_known:
        return np.zeros(0)
    yaw = float(grasp_features(frame, model, tcp[None])["yaw"][0])
    period = min(frame.period_deg, prior.yaw_period if prior is not None else 180.0, 180.0)
    targets = ([prior.target_aim().get("yaw", prior.yaw[0])] if prior is not None and prior.yaw is not None
               else list(np.arange(0, period, 90.0)))
    # The turn sign: rotating the pose about its approach axis turns the closing axis by -deg when
    # the approach points down (z into the table), +deg when it points up.
    sign = -1.0 if tcp[2, 2] < 0 else 1.0
    out = []
    for t in targets:
        d = float(np.mod(t - yaw + period / 2, period) - period / 2)
        for dd in (d, d - period, d + period):
            if abs(dd) <= reach:
                out.append(sign * dd)
    return np.asarray(out)
