"""Stage 1 of GraspCorrect: VLM-guided grasp detection by iterative visual question answering.

``GraspDetector.detect`` takes the pre-grasp frame (hand camera, W steps before the grasp), the
target's mask and the task description and returns both jaw contacts in pixels and in 3D with a
trace of every round. The paper's scheme: one grasp-guided description, then T = 4 rounds for the
left jaw and 4 for the right (with the left contact marked), keeping the top 3 each round and a
single one in the last; new candidates are drawn from a 1D Gaussian along the contour's arc
length around the kept ones (object-aware sampling). The ablations of the paper's Table 3 switch
off grasp-guided prompting (a generic description) and/or object-aware sampling (PIVOT-style 2D
Gaussian sampling over the whole image).

When a VLM's answer is unusable (unreachable, refused, unparseable) the round falls back to the
offline selector, and the detection says so: ``backend`` names who chose the contacts,
``fallback`` whether something offline stood in and ``fallback_reason`` why. With
``offline_fallback=False`` such a detection fails instead (``ok`` False, the reason given).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .annotate import annotate
from .geometry import EmptyMaskError, ObjectView, object_cloud, ordered_contour
from .selectors import Candidates, CandidateSelector, Choice, OfflineGeometrySelector, SceneContext, contour_index

log = logging.getLogger(__name__)
OFFLINE = OfflineGeometrySelector.name


class DetectionUnavailable(RuntimeError):
    """No backend produced the contacts: the VLM failed and the offline fallback is disabled."""


class _NoBackend(Exception):
    pass


@dataclass(frozen=True)
class DetectionConfig:
    """Settings of the iterative VQA (the paper's values are the defaults).

    Attributes:
        rounds: T, rounds per jaw; the last keeps one candidate.
        top_n: candidates kept per round before the last.
        num_candidates: candidates drawn per round.
        grasp_guided_prompting: ask the VLM for a task-specific description first.
        object_aware_sampling: sample on the target's contour (else PIVOT-style over the image).
        sigma0: Gaussian spread, halved every round: round r's std is ``sigma0 / 2**r`` of the
            contour length (object-aware; round 0 spreads candidates evenly instead) or
            ``4 * sigma0 / 2**r`` of the image size (PIVOT-style, whose round 0 covers the image).
        grasp_depth: how far (m) below the object's top surface the jaws touch it.
        support_z: world height (m) of the surface the object stands on (the table: 0).
        min_contact_height: the pads' centre cannot come closer to the support than this (m):
            the Panda's fingertips reach 1 cm below it, plus a margin. Thin objects (a 2 cm ring)
            are therefore touched above their mid-height.
        seed: the sampling RNG's seed.
    """

    rounds: int = 4
    top_n: int = 3
    num_candidates: int = 12
    grasp_guided_prompting: bool = True
    object_aware_sampling: bool = True
    sigma0: float = 0.08
    grasp_depth: float = 0.012
    support_z: float = 0.0
    min_contact_height: float = 0.015
    seed: int = 0

    def __post_init__(self):
        if self.rounds < 1 or self.top_n < 1 or self.num_candidates <= self.top_n:
            raise ValueError("DetectionConfig needs rounds >= 1, top_n >= 1 and num_candidates > top_n; "
                             f"got rounds={self.rounds}, top_n={self.top_n}, num_candidates={self.num_candidates}")
        if not 0 < self.sigma0 <= 1:
            raise ValueError(f"DetectionConfig.sigma0 must be in (0, 1]; got {self.sigma0}")


@dataclass
class RoundTrace:
    jaw: str
    round: int
    candidates: list  # [[x, y], ...]
    chosen: list
    prompt: str
    raw_answer: str | None
    parse_rule: str
    seconds: float
    fallback: str | None = None


@dataclass
class GraspDetection:
    """Both jaw contacts, in pixels of the pre-grasp frame and in world coordinates (m)."""

    ok: bool
    left_px: list | None = None
    right_px: list | None = None
    left_world: list | None = None
    right_world: list | None = None
    confidence: float = 0.0
    reason: str | None = None
    descriptions: dict = field(default_factory=dict)
    rounds: list = field(default_factory=list)
    vlm_calls: int = 0
    seconds: float = 0.0
    backend: str = ""  # who chose the contacts: the selector, "offline-geometry", "<vlm>+offline-geometry", or "none"
    selector: str = ""  # the selector asked first
    fallback: bool = False  # a VLM answer was unusable and something offline stood in (descriptions or rounds)
    fallback_rounds: int = 0  # rounds the offline selector answered instead of the VLM
    fallback_reason: str | None = None  # the VLM's failures: "<kind>: <message> (xN); ..."
    vlm_errors: dict = field(default_factory=dict)  # failure kind -> count
    images: dict = field(default_factory=dict, repr=False)  # name -> annotated RGB image

    @property
    def unavailable(self) -> bool:
        """No backend produced the contacts (a VLM failed, the offline fallback is disabled)."""
        return self.backend == "none"

    def save(self, folder: Path | str) -> Path:
        """Write ``detection.json`` and one PNG per round into ``folder``."""
        import cv2

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for name, img in self.images.items():
            cv2.imwrite(str(folder / f"{name}.png"), img[:, :, ::-1])
        data = {k: v for k, v in asdict(self).items() if k != "images"}
        path = folder / "detection.json"
        path.write_text(json.dumps(data, indent=2, default=float))
        return path


class GraspDetector:
    """Iterative VQA over contact candidates; see the module docstring.

    Args:
        selector: who picks candidates (default: :class:`OfflineGeometrySelector`); a
            :class:`~ms_graspcorrect.detection.selectors.VLMSelector` for a real VLM. When a VLM's
            answer is unusable, that round falls back to the offline selector (recorded).
        config: the iterative VQA's settings.
        offline_fallback: let the offline selector answer for a failed VLM (default). False: a
            VLM that gives no answer to the description or no usable ids in a round ends the
            detection at once with ``ok`` False and ``backend`` ``"none"``.
    """

    def __init__(self, selector: CandidateSelector | None = None, config: DetectionConfig | None = None,
                 offline_fallback: bool = True):
        self.selector = selector or OfflineGeometrySelector()
        self.fallback = OfflineGeometrySelector()
        self.config = config or DetectionConfig()
        self.offline_fallback = offline_fallback
        self._offline = isinstance(self.selector, OfflineGeometrySelector)
        self._warned: set[str] = set()

    def detect(self, view: ObjectView, task_desc: str, hand_closing_world: np.ndarray,
               robot_base_world: np.ndarray | None = None, keep_images: bool = True) -> GraspDetection:
        """Detect both jaw contacts on ``view``'s target.

        Args:
            view: the pre-grasp frame with the target's mask.
            task_desc: the task's instruction (goes into the grasp-guided prompt).
            hand_closing_world: (3,) the gripper's current closing direction in the world frame.
            robot_base_world: (3,) the robot base's position (default: the origin).
            keep_images: keep the annotated image of every round (for ``save``).
        """
        start = time.perf_counter()
        robot_base_world = np.zeros(3) if robot_base_world is None else robot_base_world
        cfg = self.config
        try:
            contour = ordered_contour(view.mask)
        except EmptyMaskError as e:
            return GraspDetection(ok=False, reason=str(e), backend=self.selector.name, selector=self.selector.name,
                                  seconds=time.perf_counter() - start)
        ctx = SceneContext(view, contour, object_cloud(view), np.asarray(hand_closing_world, float),
                           np.asarray(robot_base_world, float))
        rng = np.random.default_rng(cfg.seed)
        det = GraspDetection(ok=False, backend=self.selector.name, selector=self.selector.name)
        failures: list[tuple[str, str]] = []
        try:
            desc, choice = self.selector.describe(task_desc, view.rgb, cfg.grasp_guided_prompting)
            det.vlm_calls += choice.vlm_calls
            det.descriptions = dict(left=desc.left, right=desc.right, rule=desc.rule, prompt=choice.prompt,
                                    raw_answer=choice.raw)
            if choice.kind is not None:
                failures.append((choice.kind, choice.error or ""))
                if choice.raw is None and not self.offline_fallback:
                    raise _NoBackend("the grasp description")
            left = self._iterate(view, ctx, rng, desc.left, "left", None, det, keep_images, failures)
            right = self._iterate(view, ctx, rng, desc.right, "right", left, det, keep_images, failures)
        except _NoBackend as e:
            det.backend, det.vlm_errors = "none", _counts(failures)
            det.reason = (f"no backend produced the contacts: {self.selector.name} failed at {e} "
                          f"({summarize_failures(failures)}) and the offline fallback is disabled")
            if "none" not in self._warned:
                self._warned.add("none")
                log.warning("%s", det.reason)
            det.seconds = time.perf_counter() - start
            return det
        self._note(det, failures)
        det.left_px, det.right_px = left.tolist(), right.tolist()
        top = view.backproject(np.stack([left, right]))
        top[:, 2] = np.maximum(top[:, 2] - cfg.grasp_depth, cfg.support_z + cfg.min_contact_height)
        det.left_world, det.right_world = top[0].tolist(), top[1].tolist()
        on_object = [bool(view.mask[int(round(p[1])), int(round(p[0]))]) or _near_mask(view.mask, p) for p in (left, right)]
        width = float(np.linalg.norm(top[0] - top[1]))
        det.ok = all(on_object) and 0.002 < width < 0.08
        det.reason = None if det.ok else f"contacts on object: {on_object}, width {width:.3f} m"
        fallbacks = sum(r["fallback"] is not None for r in det.rounds)
        det.confidence = float(all(on_object)) * (1.0 - fallbacks / max(1, len(det.rounds)))
        det.seconds = time.perf_counter() - start
        return det

    def _note(self, det: GraspDetection, failures: list[tuple[str, str]]) -> None:
        """Fill in who answered and why a fallback did; warn once per failure kind."""
        if self._offline:
            det.backend = OFFLINE
            return
        n, total = det.fallback_rounds, len(det.rounds)
        det.backend = self.selector.name if n == 0 else OFFLINE if n == total else f"{self.selector.name}+{OFFLINE}"
        det.fallback, det.vlm_errors = bool(failures), _counts(failures)
        det.fallback_reason = summarize_failures(failures) if failures else None
        for kind, msg in failures:
            if kind not in self._warned and kind != "circuit-open":  # the client warned of an open circuit
                self._warned.add(kind)
                log.warning("VLM %s gave an unusable answer (%s: %s); the offline fallback answered",
                            self.selector.name, kind, msg)

    def _iterate(self, view, ctx, rng, description, jaw, left_px, det, keep_images, failures) -> np.ndarray:
        cfg = self.config
        chosen_pts: np.ndarray | None = None
        chosen_arc: np.ndarray | None = None
        for r in range(cfg.rounds):
            last = r == cfg.rounds - 1
            top_n = 1 if last else cfg.top_n
            cands = self._sample(view, ctx.contour, rng, r, chosen_arc, chosen_pts)
            img = annotate(view.rgb, cands.pixels, marked=left_px)
            t0 = time.perf_counter()
            choice = self.selector.choose(img, cands, ctx, description, top_n, jaw, left_px)
            fallback = None
            if not choice.ids:
                kind, error = choice.kind or "no-candidate", choice.error or "no valid ids"
                if not self._offline:
                    failures.append((kind, error))
                    if not self.offline_fallback:
                        det.vlm_calls += choice.vlm_calls
                        raise _NoBackend(f"the {jaw} jaw's round {r}")
                    det.fallback_rounds += 1
                fallback = f"unusable answer ({choice.rule}; {kind}: {error}): offline selector"
                backup = self.fallback.choose(img, cands, ctx, description, top_n, jaw, left_px)
                choice = Choice(backup.ids or (0,), choice.prompt, choice.raw, choice.rule, choice.seconds,
                                choice.vlm_calls, choice.error, choice.kind)
            det.vlm_calls += choice.vlm_calls
            ids = list(choice.ids)
            if keep_images:
                det.images[f"{jaw}_round{r}"] = annotate(view.rgb, cands.pixels, chosen=ids, marked=left_px)
            det.rounds.append(asdict(RoundTrace(jaw, r, cands.pixels.round(2).tolist(), ids, choice.prompt,
                                                choice.raw, choice.rule, time.perf_counter() - t0, fallback)))
            chosen_pts = cands.pixels[ids]
            chosen_arc = cands.arc[ids]
        return chosen_pts[0]

    def _sample(self, view, contour, rng, r, chosen_arc, chosen_pts) -> Candidates:
        cfg = self.config
        n = cfg.num_candidates
        if cfg.object_aware_sampling:
            if chosen_arc is None:
                arc = (np.arange(n) + rng.random()) * contour.length / n
            else:
                sigma = cfg.sigma0 * contour.length / 2**r
                centers = rng.choice(chosen_arc, size=n)
                arc = centers + rng.normal(0.0, sigma, n)
                arc[: len(chosen_arc)] = chosen_arc  # the kept ones stay candidates
            arc = np.mod(arc, contour.length)
            idx = contour.index(arc)
            pixels = contour.points[idx]
            return Candidates(pixels, arc, contour.normals[idx], np.zeros(n))
        h, w = view.mask.shape
        sigma = cfg.sigma0 * 4 * max(h, w) / 2**r
        mean = np.array([w / 2, h / 2]) if chosen_pts is None else chosen_pts.mean(0)
        pixels = mean + rng.normal(0.0, sigma, (n, 2))
        if chosen_pts is not None:
            pixels[: len(chosen_pts)] = chosen_pts
        pixels = np.clip(pixels, 0, [w - 1, h - 1])
        idx = np.array([contour_index(contour, p) for p in pixels])
        dist = np.linalg.norm(contour.points[idx] - pixels, axis=1)
        return Candidates(pixels, np.full(n, np.nan), contour.normals[idx], dist)


def _counts(failures: list[tuple[str, str]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for kind, _ in failures:
        out[kind] = out.get(kind, 0) + 1
    return out


def summarize_failures(failures: list[tuple[str, str]]) -> str:
    """``"<kind>: <first message> (xN); ..."`` per failure kind, in order of appearance."""
    first: dict[str, str] = {}
    for kind, msg in failures:
        first.setdefault(kind, msg)
    counts = _counts(failures)
    return "; ".join(f"{k}: {m}" + (f" (x{counts[k]})" if counts[k] > 1 else "") for k, m in first.items())


def _near_mask(mask: np.ndarray, p, radius: int = 1) -> bool:
    x, y = int(round(p[0])), int(round(p[1]))
    h, w = mask.shape
    return bool(mask[max(y - radius, 0):min(y + radius + 1, h), max(x - radius, 0):min(x + radius + 1, w)].any())
