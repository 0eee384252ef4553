"""The main job: one perturbed grasp, corrected end to end by GraspCorrect, on the offline default.

    ms-graspcorrect-demo --task StackBlocks-v1 --seed 1 --out results/demo

The noisy scripted expert runs the same scene twice: alone, and wrapped in the GraspCorrect hook
(offline geometric detection, composed goal image, geometric action, IK execution). Needs no
network, no API key and no weights. ``--route gcbc`` takes the action from the shipped GCBC
checkpoint instead (``ms_graspcorrect/weights/gcbc_cpu.pt``; train one with
ms-graspcorrect-train-gcbc and pass ``--checkpoint``). Writes:

- ``before_after.png``: the pre-grasp frame, the policy's grasp o_t(g), the detection's last round,
  the goal image, the hand camera once the corrected jaws closed, and both episodes' last frames;
- ``trace.json`` and ``log/``: every stage's output and timing (``log/images`` holds each image);
- ``correction.rrd``: the rerun recording (open it with ``rerun results/demo/correction.rrd``);
- ``summary.md``: success without and with the correction.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import tyro

from ms_graspcorrect.cli.errors import guarded
from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.cameras import capture
from ms_graspcorrect.correction import CorrectionConfig, GraspCorrect
from ms_graspcorrect.detection.detector import GraspDetector
from ms_graspcorrect.detection.selectors import vlm_selector_from_cli
from ms_graspcorrect.envs import episode_steps, make_env
from ms_graspcorrect.grasp_moment import HAND_CAMERA
from ms_graspcorrect.visualize import banner, hstack, save_png, titled


@dataclass
class Args:
    task: str = "StackBlocks-v1"
    """Task id (this package's tasks or a supported stock task)."""
    seed: int = 1
    """Scene seed; the grasp noise is drawn from it too."""
    out: Path = Path("results/demo")
    """Output folder."""
    route: Literal["geometric", "gcbc"] = "geometric"
    """The action route: the geometric one (no weights) or the GCBC policy (the shipped checkpoint
    unless --checkpoint)."""
    checkpoint: Path | None = None
    """A GCBC checkpoint for --route gcbc (default: ms_graspcorrect/weights/gcbc_cpu.pt)."""
    vlm_base_url: str | None = None
    """An OpenAI-compatible chat endpoint for the detection stage; default: the offline selector."""
    vlm_model: str | None = None
    """The VLM's model name."""
    vlm_api_key_env: str | None = None
    """The environment variable that holds the VLM's API key (read from there only, never logged)."""


def _episode(env, hook, seed: int):
    """Run the noisy expert; returns (success, correction record, hand frame after the correction)."""
    e = hook if hook is not None else env
    expert = ScriptedExpert(env, noise=GraspNoise())
    e.reset(seed=seed)
    expert.reset(seed)
    record, after, info, held = None, None, {}, None
    steps = 0
    # A task of several grasps plans each in turn; 1000 steps at most whatever happens.
    while steps < 1000 and (steps < expert.horizon + 40 or not expert.finished):
        steps += 1
        if hook is None or not hook.correcting.any():
            held = expert.act()  # the expert waits while the hook drives the arm
        _, _, _, _, info = e.step(held)
        for r in info.get("graspcorrect", []):
            record = r
            if r["outcome"] == "corrected":
                after = capture(env, [HAND_CAMERA])[HAND_CAMERA].rgb[0]
    scene = env.render()
    return bool(info["success"][0]), record, after, scene[0].cpu().numpy()


def _warn_unseen_task(hook, task: str) -> None:
    """A GCBC policy corrects the tasks it was trained on; say so when the demo's is not one."""
    policy = getattr(hook.route, "policy", None)
    if policy is None:
        return
    seen = policy.tasks
    if seen and task not in seen:
        print(f"note: the GCBC checkpoint was trained on {', '.join(seen)}, not {task}: expect a weaker correction")


def run(argv: list[str] | None = None) -> dict:
    """The command with its result returned (for scripts and tests); ``main`` is the console entry."""
    args = tyro.cli(Args, args=argv)
    selector = vlm_selector_from_cli(args.vlm_base_url, args.vlm_model, args.vlm_api_key_env)
    args.out.mkdir(parents=True, exist_ok=True)
    env = make_env(args.task, render=True, max_episode_steps=episode_steps(args.task) + 100)
    ok_without, _, _, scene_without = _episode(env, None, args.seed)
    checkpoint = None if args.checkpoint is None else str(args.checkpoint)
    hook = GraspCorrect(env, CorrectionConfig(log_dir=str(args.out / "log"), rerun_path=str(args.out / "correction.rrd"),
                                              detect="always", keep_images=True, route=args.route, checkpoint=checkpoint),
                       detector=GraspDetector(selector=selector))
    _warn_unseen_task(hook, args.task)
    ok_with, record, after, scene_with = _episode(env, hook, args.seed)
    hook.close()
    env.close()
    if record is None:
        raise SystemExit(f"the hook did not trigger on {args.task} seed {args.seed}; try another seed")
    images = hook.records[-1].images
    tiles = [titled(images["pre_grasp"], "o_t(g)-W (pre-grasp)"), titled(images["grasp"], "o_t(g): policy's grasp")]
    rounds = sorted(k for k in images if k.startswith("detection_right"))
    if rounds:
        tiles.append(titled(images[rounds[-1]], "detection (last round)"))
    if "goal" in images:
        tiles.append(titled(images["goal"], "goal image o*_t(g)"))
    if after is not None:
        tiles.append(titled(after, "corrected, jaws closed"))
    row1 = banner(hstack(tiles), f"{args.task} seed {args.seed}: {record['outcome']}"
                  + (f" ({record['reason']})" if record["reason"] else
                     f", moved {record['shift_mm']:.0f} mm / {record['turn_deg']:.0f} deg"))
    row2 = banner(hstack([titled(scene_without, f"without: {'success' if ok_without else 'fail'}", 384),
                          titled(scene_with, f"with GraspCorrect: {'success' if ok_with else 'fail'}", 384)]),
                  "end of episode")
    width = max(row1.shape[1], row2.shape[1])
    fig = np.concatenate([np.pad(r, ((0, 4), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in (row1, row2)])
    save_png(args.out / "before_after.png", fig)
    (args.out / "trace.json").write_text(json.dumps(record, indent=1))
    table = (f"| {args.task} seed {args.seed} | without | with GraspCorrect |\n|---|---|---|\n"
             f"| success | {ok_without} | {ok_with} |\n")
    (args.out / "summary.md").write_text(table)
    print(f"\n{args.task} seed {args.seed}: correction {record['outcome']}"
          + (f": {record['reason']}" if record["reason"] else ""))
    print("stage seconds:", json.dumps(record["seconds"]))
    print(f"contacts of the executed grasp (world, m): {record['contacts']}")
    print(f"goal image: {'made' if record['goal_ok'] else 'none: ' + record['goal_reason']}; "
          f"grasp moved {record['shift_mm']} mm, turned {record['turn_deg']} deg")
    print(table)
    print(f"wrote {args.out / 'before_after.png'}, {args.out / 'trace.json'}, {args.out / 'correction.rrd'}")
    return dict(without=ok_without, with_=ok_with, record=record)


main = guarded(run)


if __name__ == "__main__":
    main()
