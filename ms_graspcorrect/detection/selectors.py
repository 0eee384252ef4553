"""Who picks among the candidates: a VLM (through the paper's prompts) or an offline geometric scorer.

Both implement :class:`CandidateSelector`. The offline selector is the default: it needs no
network and scores candidates from the image, mask, depth and camera pose only (what a real robot
has), never from simulator state:

- antipodality: the jaw's inward normal against the surface normal where the closing ray leaves
  the object (from the mask's contour),
- width: the object's 3D width along the closing ray must fit the gripper's opening,
- centrality: the grasp's midpoint close to the object's centre (in 3D),
- least wrist turn: the closing direction close to the hand's current one (from the hand
  camera's pose), then the side of the object nearer the robot,
- the description: a few keywords ("rim", "handle", "edge", "wall", "centre") move the preference.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .geometry import Contour, ObjectCloud, ObjectView, march_across
from .prompts import JawDescriptions, grasp_prompt, parse_jaw_descriptions, parse_points, vqa_prompt
from .vlm import VLM, OpenAIChatVLM, VLMConfig, VLMReply

GRIPPER_MAX_WIDTH = 0.075  # m; the Panda opens to 0.08, keep a margin for the approach


@dataclass
class Candidates:
    """One round's candidates with the geometry the offline selector scores them by.

    Attributes:
        pixels: (N, 2) image positions (x, y) drawn on the annotated image.
        arc: (N,) arc positions on the contour (NaN for free image samples, PIVOT-style).
        normals: (N, 2) inward image normals at the nearest contour point.
        on_contour: (N,) distance (pixels) from each candidate to the contour.
    """

    pixels: np.ndarray
    arc: np.ndarray
    normals: np.ndarray
    on_contour: np.ndarray


@dataclass
class Choice:
    """A selector's answer; ``kind`` and ``error`` say why it is unusable (see :class:`~.vlm.VLMReply`:
    a transport kind, ``circuit-open``, or ``unparseable`` for an answer the parsers cannot read)."""

    ids: tuple[int, ...]
    prompt: str
    raw: str | None
    rule: str
    seconds: float = 0.0
    vlm_calls: int = 0
    error: str | None = None
    kind: str | None = None


class CandidateSelector(Protocol):
    name: str

    def describe(self, task_desc: str, image: np.ndarray, guided: bool) -> tuple[JawDescriptions, Choice]: ...

    def choose(self, annotated: np.ndarray, cands: Candidates, context: SceneContext, description: str,
               top_n: int, jaw: str, left_px: np.ndarray | None) -> Choice: ...


@dataclass
class SceneContext:
    """What the offline selector may know: the view, the contour, the object's 3D cloud and the
    hand's closing axis (from the hand camera's pose)."""

    view: ObjectView
    contour: Contour
    cloud: ObjectCloud
    hand_closing_world: np.ndarray  # (3,) the gripper's current closing direction, world frame
    robot_base_world: np.ndarray  # (3,)


class VLMSelector:
    """Asks a :class:`VLM` with the paper's prompts; see ``prompts.py``."""

    def __init__(self, vlm: VLM):
        self.vlm = vlm
        self.name = vlm.name

    def describe(self, task_desc, image, guided):
        if not guided:
            d = parse_jaw_descriptions(None)
            return d, Choice((), "", None, "generic")
        prompt = grasp_prompt(task_desc)
        reply = self.vlm.ask(prompt, [image])
        d = parse_jaw_descriptions(reply.text)
        kind, error = _failure(reply, d.rule != "generic", "no 'Left: ... Right: ...' sentences")
        return d, Choice((), prompt, reply.text, d.rule, reply.seconds, reply.attempts, error, kind)

    def choose(self, annotated, cands, context, description, top_n, jaw, left_px):
        prompt = vqa_prompt(description, top_n, right_jaw=jaw == "right")
        reply = self.vlm.ask(prompt, [annotated])
        parsed = parse_points(reply.text, len(cands.pixels), top_n)
        kind, error = _failure(reply, bool(parsed.ids), f"no candidate ids in 0..{len(cands.pixels) - 1}")
        return Choice(parsed.ids, prompt, reply.text, parsed.rule, reply.seconds, reply.attempts, error, kind)


def _failure(reply: VLMReply, parsed: bool, what: str) -> tuple[str | None, str | None]:
    """(kind, error) of an unusable reply: the backend's own, or ``unparseable`` for a text the
    parser could not read."""
    if reply.text is None:
        return reply.kind or "error", reply.error or "no answer"
    if not parsed:
        return "unparseable", f"unparseable answer ({what}): {reply.text[:80]!r}"
    return None, None


def vlm_selector_from_cli(base_url: str | None, model: str | None = None, api_key_env: str | None = None,
                          **config) -> VLMSelector | None:
    """The selector that CLI flags ``--vlm-base-url``, ``--vlm-model`` and ``--vlm-api-key-env`` ask for.

    ``base_url`` None: ``None`` (the detector's offline selector); then the other two must be
    None too. Otherwise a :class:`VLMSelector` over :class:`~.vlm.OpenAIChatVLM`; ``model``
    defaults as in :class:`~.vlm.VLMConfig`. The API key is read from the environment variable
    named ``api_key_env`` only (None: no key, e.g. a local server; ``$OPENAI_API_KEY`` is not read
    implicitly), so it never appears on a command line. ``config``: other :class:`~.vlm.VLMConfig`
    fields (``timeout_s``, ``max_retries``, ``failure_threshold``, ``cooldown_s``, ...).

    Raises ``ValueError`` with a one-line message (the CLIs print it and exit 2) for a variable that is named but unset or empty,
    flags given without a base URL, or an invalid setting.
    """
    if base_url is None:
        if model is not None or api_key_env is not None:
            raise ValueError("--vlm-model and --vlm-api-key-env need --vlm-base-url "
                             "(the endpoint, e.g. http://localhost:11434/v1)")
        return None
    key = ""
    if api_key_env is not None:
        key = os.environ.get(api_key_env, "")
        if not key:
            state = "empty" if api_key_env in os.environ else "not set"
            raise ValueError(f"--vlm-api-key-env names ${api_key_env}, which is {state} in the environment")
    try:
        return VLMSelector(OpenAIChatVLM(VLMConfig(base_url=base_url, model=model, api_key=key, **config)))
    except ValueError as e:
        raise ValueError(f"VLM settings: {e}") from None


class OfflineGeometrySelector:
    """Scores candidates by contact geometry (no network, no simulator state)."""

    name = "offline-geometry"

    def describe(self, task_desc, image, guided):
        d = parse_jaw_descriptions(None)
        if guided:
            d = JawDescriptions(f"Position the left gripper for '{task_desc}'",
                                f"Position the right gripper for '{task_desc}'", "offline")
        return d, Choice((), "", None, d.rule)

    def scores(self, cands: Candidates, ctx: SceneContext, description: str, jaw: str,
               left_px: np.ndarray | None) -> np.ndarray:
        view, contour = ctx.view, ctx.contour
        n = len(cands.pixels)
        out = np.full(n, -np.inf)
        centroid, extent = ctx.cloud.center, ctx.cloud.extent
        words = description.lower()
        partner = None  # the right jaw aims at the exit point of the left jaw's closing ray
        if jaw == "right" and left_px is not None:
            partner = march_across(view.mask, left_px, contour.normals[contour_index(contour, left_px)])
        for i, (px, normal) in enumerate(zip(cands.pixels, cands.normals)):
            exit_px = march_across(view.mask, px, normal)
            a, b = view.backproject(np.stack([px, exit_px]))
            width = float(np.linalg.norm((b - a)[:2]))
            if not 0.004 <= width <= GRIPPER_MAX_WIDTH:
                continue
            j = int(np.argmin(np.linalg.norm(contour.points - exit_px, axis=1)))
            antipodal = max(0.0, -float(np.dot(normal, contour.normals[j])))
            mid = (a + b) / 2
            central = float(np.linalg.norm((mid - centroid)[:2])) / extent
            closing = (b - a)[:2] / (width + 1e-9)
            turn = 1.0 - abs(float(np.dot(closing, ctx.hand_closing_world[:2])))
            toward_base = ctx.robot_base_world[:2] - centroid[:2]
            toward_base /= np.linalg.norm(toward_base) + 1e-9
            near_side = float(np.dot((mid - centroid)[:2], toward_base)) / extent  # > 0: robot side
            # A narrower grasp is the safer of two equally antipodal ones (a ring's wall, not its width).
            score = 2.0 * antipodal - 2.0 * central - 1.0 * turn + 0.5 * near_side - 0.5 * width / GRIPPER_MAX_WIDTH
            if re.search(r"\b(rim|wall|edge|side)\b", words):
                score += 0.5 * (1.0 - width / GRIPPER_MAX_WIDTH)  # a pinch on a thin part
            if re.search(r"\b(cent(er|re)|middle|body)\b", words):
                score -= 1.0 * central
            score -= 0.05 * cands.on_contour[i]  # PIVOT-style samples off the contour
            if partner is not None:
                score = 2.0 * antipodal - float(np.linalg.norm(px - partner)) / 4.0 - 0.05 * cands.on_contour[i]
            out[i] = score
        return out

    def choose(self, annotated, cands, context, description, top_n, jaw, left_px):
        s = self.scores(cands, context, description, jaw, left_px)
        order = [int(i) for i in np.argsort(-s) if np.isfinite(s[i])]
        return Choice(tuple(order[:top_n]), "", None, "scores" if order else "none")


def contour_index(contour: Contour, px: np.ndarray) -> int:
    return int(np.argmin(np.linalg.norm(contour.points - np.asarray(px), axis=1)))
