"""Does the hook choose on a noisy frame what it chooses on the exact one?

Runs a task's episodes with the hook under realistic sensing (condition ``with-realistic``, fresh
scenes, seed sets from 0) and keeps, at each choice the hook made, what it chose from: the exact
pre-grasp frame (before the sensor), the policy's TCP, the jaws' span, the task's prior. Then,
offline, for ``--draws`` fresh noise draws of each frame, it makes the choice again
(``choose_grasp``, the search alone: no detector proposals, no whole view) on the exact frame and
on the noisy one repaired each way of ``--band-tests``, and counts:

- corrections the exact frame asks for that the noisy one finds at the same place (within 6 mm and
  12 deg; the turn ignored on a round object), elsewhere, or not at all (no stable grasp: kept);
- grasps the exact frame keeps as stable that the noisy one keeps too, or not.

    python benchmarks/sensing_choices.py --task PlaceCups-v1 --episodes 30 --draws 3
    python benchmarks/sensing_choices.py --task StackCups-v2 --episodes 30 --cache /tmp/sc2.pkl
    python benchmarks/sensing_choices.py --task StackCups-v2 --cache /tmp/sc2.pkl --repaired-straight-ratio 0.2

About 2-5 minutes a task for 30 episodes on one core, most of it the episodes; ``--cache`` keeps
them. docs/sensing.md quotes its numbers.
"""

from __future__ import annotations

import argparse
import os
import pickle
from collections import Counter
from dataclasses import replace

import numpy as np

from ms_graspcorrect.correction import hook, seeing, stability
from ms_graspcorrect.correction.grasp_choice import choose_on_frame
from ms_graspcorrect.evaluation.with_without import EpisodeRunner
from ms_graspcorrect.grasp_moment import robot_segmentation_ids
from ms_graspcorrect.perception_repair import PerceptionConfig, repair_frame
from ms_graspcorrect.sensing import SensingConfig, Sensor, ground_segmentation_ids


def hook_choices(task: str, policy: str, episodes: int) -> list[dict]:
    """What the hook chose from at each of its choices in ``episodes`` episodes (seed set i // 10,
    episode i % 10): the exact pre-grasp frame and the choice's other inputs."""
    raw_of, last, items = {}, {}, []
    see, pre_grasp, choose = seeing.HookEyes.see, seeing.HookEyes.pre_grasp, hook.choose_grasp

    def spy_see(self, frame, aside=False):
        out = see(self, frame, aside=aside)
        if out is not None:
            raw_of[id(out)] = frame
        return out

    def spy_pre_grasp(self, env, snapshots, twin, b, shadow, target_id):
        out = pre_grasp(self, env, snapshots, twin, b, shadow, target_id)
        last.update(pre=out[1][0], target=target_id, env=env)
        return out

    def spy_choose(model, tcp, half_span, prior, **kw):
        env = last["env"]
        items.append(dict(raw=raw_of[id(last["pre"])], target=last["target"], tcp=tcp, half_span=half_span, prior=prior,
                          robot=list(robot_segmentation_ids(env)), ground=list(ground_segmentation_ids(env)),
                          stability=kw.get("stability"), config=kw.get("config"), base_yaw=kw.get("base_yaw", 0.0),
                          name=kw.get("target")))
        return choose(model, tcp, half_span, prior, **kw)

    seeing.HookEyes.see, seeing.HookEyes.pre_grasp, hook.choose_grasp = spy_see, spy_pre_grasp, spy_choose
    runner = EpisodeRunner(fresh_scene=True)
    try:
        for i in range(episodes):
            runner.run((task, policy, "with-realistic", i // 10, i % 10))
    finally:
        seeing.HookEyes.see, seeing.HookEyes.pre_grasp, hook.choose_grasp = see, pre_grasp, choose
        runner.close()
    return items


def choice_on(frame, item: dict):
    return choose_on_frame(frame, item["target"], np.array(item["robot"]), item["tcp"], item["half_span"],
                           item["prior"], stability=item["stability"], config=item["config"],
                           base_yaw=item.get("base_yaw", 0.0), name=item.get("name"))


def _kind(choice) -> str:
    if choice is None or (choice.keep and not choice.reason.startswith("policy-grasp-stable")):
        return "kept"  # no stable grasp found, or nothing seen
    return "stable" if choice.keep else "correct"


def _apart(exact, noisy) -> tuple[float, float]:
    """(mm, deg) between two chosen grasps (the turn of the closing axis; 0 on a round object)."""
    a, b = exact.pose, noisy.pose
    mm = 1000 * float(np.linalg.norm(a[:2, 3] - b[:2, 3]))
    deg = abs((np.degrees(np.arctan2(a[1, 1], a[0, 1]) - np.arctan2(b[1, 1], b[0, 1])) + 90) % 180 - 90)
    return mm, 0.0 if exact.policy.get("object", {}).get("period_deg", 1) is None else float(deg)


def compare(items: list[dict], perception: PerceptionConfig, draws: int) -> Counter:
    out = Counter()
    for k, item in enumerate(items):
        exact = choice_on(item["raw"], item)
        ek = _kind(exact)
        for d in range(draws):
            sensor = Sensor(SensingConfig(mode="realistic"), item["robot"], item["ground"])
            sensor.reset(1000 * k + d)
            seen = repair_frame(sensor.see(item["raw"]), item["robot"], perception, item["ground"])
            noisy = choice_on(seen, item)
            nk = _kind(noisy)
            out[f"exact {ek}"] += 1
            if ek == "correct":
                if nk == "correct":
                    mm, deg = _apart(exact, noisy)
                    out["same place" if mm <= 6 and deg <= 12 else "elsewhere"] += 1
                else:
                    out["kept" if nk == "kept" else "kept as stable"] += 1
            elif ek == "stable":
                out["stable kept" if nk == "stable" else "stable corrected" if nk == "correct" else "stable: none found"] += 1
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="PlaceCups-v1")
    ap.add_argument("--policy", default="expert")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--draws", type=int, default=3)
    ap.add_argument("--band-tests", nargs="+", default=["surface", "mean"])
    ap.add_argument("--repaired-straight-ratio", type=float, default=stability.REPAIRED_STRAIGHT_RATIO,
                    help="the outline's straightness ratio on repaired views (0.2 before this round, as on exact ones)")
    ap.add_argument("--repaired-patch-gap", type=int, default=stability.REPAIRED_PATCH_GAP,
                    help="the longest gap (pad bins) in a repaired outline's patch that counts as touched (0 before this round)")
    ap.add_argument("--cache", help="a pickle of the collected choices: read when it exists, else written")
    args = ap.parse_args()
    stability.REPAIRED_STRAIGHT_RATIO = args.repaired_straight_ratio
    stability.REPAIRED_PATCH_GAP = args.repaired_patch_gap
    if args.cache and os.path.exists(args.cache):
        with open(args.cache, "rb") as f:
            items = pickle.load(f)
    else:
        items = hook_choices(args.task, args.policy, args.episodes)
        if args.cache:
            with open(args.cache, "wb") as f:
                pickle.dump(items, f)
    print(f"{args.task} ({args.policy}), {args.episodes} episodes: {len(items)} choices, {args.draws} noise draws each; "
          f"straightness ratio on repaired views {args.repaired_straight_ratio}, patch gap {args.repaired_patch_gap}")
    print("| band test | corrections asked (exact) | found at the same place | elsewhere | none found (kept) "
          "| stable (exact) | kept as stable | corrected |")
    print("|---|---|---|---|---|---|---|---|")
    for test in args.band_tests:
        c = compare(items, replace(PerceptionConfig(), band_test=test), args.draws)
        print(f"| {test} | {c['exact correct']} | {c['same place']} | {c['elsewhere']} | {c['kept'] + c['kept as stable']} "
              f"| {c['exact stable']} | {c['stable kept']} | {c['stable corrected']} |", flush=True)


if __name__ == "__main__":
    main()
