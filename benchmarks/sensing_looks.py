"""Does the second look measure on a noisy frame the move it measures on the exact one?

Runs a task's episodes with the hook under realistic sensing (condition ``with-realistic``, fresh
scenes, seed sets from 0) and keeps, at each second look (:func:`~ms_graspcorrect.correction.
look_again.follow_object`, once the hand has backed off), what it measured against: the object's
frame from the choice, and the exact frame the hand camera rendered. Then, offline, it measures the
object's move again from the exact frame and from ``--draws`` fresh noise draws of it (repaired,
as the hook sees them), against the same earlier frame, and counts the noisy looks that:

- agree with the exact one (within 3 mm and 5 deg), differ by more, or differ in turn by more
  than 20 deg (turns compared mod 360: a square's turns 90 deg apart count as off);
- find no fit, or do not see the object, on either frame ("other", by which).

Both are measured by the rules the hook applies to repaired views (the earlier frame was seen
through the noise, so the exact frame's stricter fit would compare it with a noisy one).

It prints the episodes' successes too (the hook as it is in this tree).

    python benchmarks/sensing_looks.py --task PlaceCups-v2 --episodes 30 --draws 3
    python benchmarks/sensing_looks.py --task InsertPeg-v2 --cache /tmp/ip2_looks.pkl

About 4-6 minutes a task for 30 episodes on one core, most of it the episodes; ``--cache`` keeps
them. docs/sensing.md quotes its numbers.
"""

from __future__ import annotations

import argparse
import os
import pickle
from collections import Counter
from dataclasses import replace

import numpy as np

from ms_graspcorrect.correction import hook, look_again
from ms_graspcorrect.correction.stability import ObjectModel
from ms_graspcorrect.detection.geometry import ObjectView
from ms_graspcorrect.evaluation.with_without import EpisodeRunner
from ms_graspcorrect.grasp_moment import HAND_CAMERA, robot_segmentation_ids
from ms_graspcorrect.perception_repair import repair_frame
from ms_graspcorrect.sensing import SensingConfig, Sensor, ground_segmentation_ids


def hook_looks(task: str, policy: str, episodes: int) -> tuple[list[dict], list[bool]]:
    """Each second look's inputs in ``episodes`` episodes (seed set i // 10, episode i % 10), and
    each episode's success."""
    looks, raw = [], {}
    capture, follow = look_again.capture, hook.follow_object

    def spy_capture(env, names):
        raw["frames"] = capture(env, names)
        return raw["frames"]

    def spy_follow(env, ik, config, b, look, see=None):
        out = follow(env, ik, config, b, look, see=see)
        looks.append(dict(look=look, raw=raw["frames"][HAND_CAMERA][b], rec=out[0], config=config,
                          robot=list(robot_segmentation_ids(env)), ground=list(ground_segmentation_ids(env))))
        return out

    look_again.capture, hook.follow_object = spy_capture, spy_follow
    runner, success = EpisodeRunner(fresh_scene=True), []
    try:
        for i in range(episodes):
            success.append(bool(runner.run((task, policy, "with-realistic", i // 10, i % 10))["success"]))
    finally:
        look_again.capture, hook.follow_object = capture, follow
        runner.close()
    return looks, success


def measured_move(look: dict, model: ObjectModel) -> tuple[float, float] | None:
    """(mm, deg) of the object's move from ``look``'s frame to ``model``, as the second look
    measures it (:func:`~ms_graspcorrect.correction.look_again.object_move`); ``None``: no fit."""
    move = look_again.object_move(look, model)
    return None if move is None else (1000 * float(np.linalg.norm(move[0])), float(move[1]))


def compare(looks: list[dict], draws: int) -> Counter:
    out = Counter()
    for k, item in enumerate(looks):
        look, cfg, raw = item["look"], item["config"], item["raw"]
        robot = np.array(item["robot"])

        def move(frame):
            mask = frame.segmentation[0] == look["target_id"]
            if mask.sum() < cfg.min_pixels:
                return "unseen"
            model = ObjectModel.before_grasp(ObjectView.from_frame(frame, mask), frame.segmentation[0], robot,
                                             look["tcp"], cfg.stability)
            return measured_move(look, replace(model, robust=True))  # the exact frame by the noisy rules too

        exact = move(raw)
        for d in range(draws):
            sensor = Sensor(SensingConfig(mode="realistic"), item["robot"], item["ground"])
            sensor.reset(1000 * k + d)
            noisy = move(repair_frame(sensor.see(raw), item["robot"], cfg.perception, item["ground"]))
            out["looks"] += 1
            if exact in (None, "unseen") or noisy in (None, "unseen"):
                out[f"exact {'fit' if isinstance(exact, tuple) else exact or 'no fit'}, "
                    f"noisy {'fit' if isinstance(noisy, tuple) else noisy or 'no fit'}"] += 1
                continue
            (e_mm, e_deg), (n_mm, n_deg) = exact, noisy
            turn = abs((n_deg - e_deg + 180) % 360 - 180)
            out["agree" if abs(n_mm - e_mm) <= 3 and turn <= 5 else "turn off > 20 deg" if turn > 20 else "differ"] += 1
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="PlaceCups-v2")
    ap.add_argument("--policy", default="expert")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--draws", type=int, default=3)
    ap.add_argument("--cache", help="a pickle of the collected looks: read when it exists, else written")
    args = ap.parse_args()
    if args.cache and os.path.exists(args.cache):
        with open(args.cache, "rb") as f:
            looks, success = pickle.load(f)
    else:
        looks, success = hook_looks(args.task, args.policy, args.episodes)
        if args.cache:
            with open(args.cache, "wb") as f:
                pickle.dump((looks, success), f)
    followed = sum(bool(x["rec"].get("followed")) for x in looks)
    print(f"{args.task} ({args.policy}), {len(success)} episodes: {sum(success)} successes; {len(looks)} second looks, "
          f"{followed} followed; {args.draws} noise draws each")
    c = compare(looks, args.draws)
    print("| noisy looks | agree with the exact one | differ (> 3 mm or 5 deg) | turn off > 20 deg | other |")
    print("|---|---|---|---|---|")
    other = {k: v for k, v in c.items() if k not in ("looks", "agree", "differ", "turn off > 20 deg")}
    print(f"| {c['looks']} | {c['agree']} | {c['differ']} | {c['turn off > 20 deg']} | "
          f"{', '.join(f'{k}: {v}' for k, v in sorted(other.items())) or '-'} |")


if __name__ == "__main__":
    main()
