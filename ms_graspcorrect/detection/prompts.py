"""The paper's prompts (appendix A.1), verbatim, and the parsers for their answers.

Answers are parsed defensively: JSON first, then progressively looser fallbacks, and every parser
says which rule it used, so a trace shows how each answer was read.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

GRASP_PROMPT = (
    "You are a robot equipped with a parallel-jaw gripper, performing the task '{task_desc}'. "
    "Analyze the provided pre-grasp pose of an object and specify precise contact positions for each "
    "robot gripper to achieve a stable grasp. Describe the contact position as much detail as possible "
    "using numerical expressions. Avoid using exact coordinates. Respond in the format: "
    "'Left: [1 sentence starting with ''Position the left gripper'']. "
    "Right: [1 sentence starting with ''Position the right gripper'']'. Let's think step by step."
)

VQA_PROMPT = (
    "INSTRUCTIONS: You are tasked to locate an object, region, or point in space in the given annotated "
    "image according to a description. The image is annotated with numbered circles.\n"
    "Choose the top {top_n} circles that have the most overlap with and/or is closest to what the "
    "description is describing in the image.\n"
    "You are a five-time world champion in this game. Give a one sentence analysis of why you chose "
    'those points. Provide your answer at the end in a valid JSON of this format:\n{{"points": []}}.\n'
    "DESCRIPTION: {description}\n"
    "IMAGE:"
)

RIGHT_JAW_NOTE = "Be aware that the red circle indicates the left gripper's contact position."

#: Used where grasp-guided prompting is ablated (PIVOT-style): a generic description per jaw.
GENERIC_DESCRIPTIONS = {
    "left": "the point where the left gripper should touch the object to pick it up",
    "right": "the point where the right gripper should touch the object to pick it up",
}


def grasp_prompt(task_desc: str) -> str:
    return GRASP_PROMPT.format(task_desc=task_desc)


def vqa_prompt(description: str, top_n: int, right_jaw: bool) -> str:
    text = VQA_PROMPT.format(top_n=top_n, description=description)
    if right_jaw:
        text = text.replace("\nIMAGE:", f" {RIGHT_JAW_NOTE}\nIMAGE:")
    return text


@dataclass(frozen=True)
class ParsedPoints:
    """Candidate ids read from an answer; ``rule`` says how (json, json-like, numbers, none)."""

    ids: tuple[int, ...]
    rule: str
    dropped: tuple[int, ...] = ()


def parse_points(text: str | None, num_candidates: int, top_n: int) -> ParsedPoints:
    """Candidate ids (0-based, as drawn on the image) from a VQA answer.

    Out-of-range and repeated ids are dropped (and reported); at most ``top_n`` are kept.
    """
    if not text:
        return ParsedPoints((), "none")
    raw, rule = None, "none"
    for match in reversed(list(re.finditer(r"\{[^{}]*\}", text))):
        try:
            obj = json.loads(match.group(0))
        except json.JSONDecodeError:
            continue
        if isinstance(obj, dict) and isinstance(obj.get("points"), list):
            raw, rule = obj["points"], "json"
            break
    if raw is None:
        m = re.search(r"points\W*\[([^\]]*)\]", text, flags=re.IGNORECASE)
        if m:
            raw, rule = re.findall(r"-?\d+", m.group(1)), "json-like"
    if raw is None:
        tail = text[-200:]
        raw, rule = re.findall(r"(?<![\d.])-?\d+(?!\.\d|\d)", tail), "numbers"  # integers, not decimals
    ids, dropped = [], []
    for x in raw:
        if isinstance(x, bool) or (isinstance(x, float) and not x.is_integer()):
            dropped.append(x)
            continue
        try:
            i = int(x)
        except (TypeError, ValueError, OverflowError):
            continue
        if 0 <= i < num_candidates and i not in ids:
            ids.append(i)
        else:
            dropped.append(i)
    if not ids:
        rule = "none"
    return ParsedPoints(tuple(ids[:top_n]), rule, tuple(dropped))


@dataclass(frozen=True)
class JawDescriptions:
    left: str
    right: str
    rule: str


def parse_jaw_descriptions(text: str | None) -> JawDescriptions:
    """The ``Left: ...`` / ``Right: ...`` sentences of a grasp-guided answer."""
    if text:
        text = text.replace("**", "").replace("__", "")  # markdown emphasis around "Left:"
        left = re.search(r"Left\s*:\s*\[?\s*(Position the left gripper.*?)\s*\]?\.?\s*(?=Right\s*:|\n|$)", text,
                         flags=re.IGNORECASE | re.DOTALL)
        right = re.search(r"Right\s*:\s*\[?\s*(Position the right gripper[^\n\]]*)", text, flags=re.IGNORECASE)
        if left and right:
            return JawDescriptions(left.group(1).strip(" .'\""), right.group(1).strip(" .'\""), "format")
        # A sentence ends at a full stop that is not a decimal point ("1.5 cm" stays whole).
        left = re.search(r"(Position the left gripper(?:[^.\n]|(?<=\d)\.(?=\d))*)", text, flags=re.IGNORECASE)
        right = re.search(r"(Position the right gripper(?:[^.\n]|(?<=\d)\.(?=\d))*)", text, flags=re.IGNORECASE)
        if left and right:
            return JawDescriptions(left.group(1).strip(), right.group(1).strip(), "sentences")
    return JawDescriptions(GENERIC_DESCRIPTIONS["left"], GENERIC_DESCRIPTIONS["right"], "generic")
