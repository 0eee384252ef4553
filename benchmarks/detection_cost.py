"""Cost of one grasp detection on this CPU: a table, no assertions.

    .venv/bin/python benchmarks/detection_cost.py [--seeds 5]

For each task: local compute per detection with the offline selector, and with the VLM scheme
(1 description + T rounds x 2 jaws) against an instant in-process stand-in that answers in the
paper's format, so the time shown is everything but the VLM's own latency; plus VLM calls per
detection and the one-off cost of rendering the pre-grasp frame.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ms_graspcorrect.baselines import GraspNoise
from ms_graspcorrect.detection.detector import GraspDetector
from ms_graspcorrect.detection.selectors import VLMSelector
from ms_graspcorrect.detection.vlm import VLMReply
from ms_graspcorrect.evaluation.detection import pre_grasp_view
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.tasks import TASK_IDS


class InstantVLM:
    """Answers at once: a grasp description, then the first top_n ids."""

    name = "instant-stand-in"

    def __init__(self):
        self.calls = 0

    def ask(self, prompt, images=()):
        self.calls += 1
        if prompt.startswith("You are a robot"):
            return VLMReply("Left: Position the left gripper on the near face. Right: Position the right gripper on the far face.")
        return VLMReply('{"points": [0, 1, 2]}')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    rows = []
    for task in TASK_IDS:
        env = make_env(task)
        t_off, t_vlm, calls, t_view = [], [], [], []
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            view, closing, base = pre_grasp_view(env, seed, GraspNoise())
            t_view.append(time.perf_counter() - t0)
            desc = env.unwrapped.task_description[0]
            det = GraspDetector().detect(view, desc, closing, base, keep_images=False)
            t_off.append(det.seconds)
            vlm = InstantVLM()
            det = GraspDetector(selector=VLMSelector(vlm)).detect(view, desc, closing, base, keep_images=False)
            t_vlm.append(det.seconds)
            calls.append(vlm.calls)
        env.close()
        rows.append((task, np.median(t_off) * 1000, np.median(t_vlm) * 1000, np.mean(calls), np.median(t_view[1:] or t_view)))
        print(f"done {task}", flush=True)
    print("\n| task | offline selector, ms/detection | VLM scheme, local ms/detection | VLM calls/detection | expert approach + render of the pre-grasp frame, s |")
    print("|---|---|---|---|---|")
    for task, off, vl, c, view in rows:
        print(f"| {task} | {off:.0f} | {vl:.0f} | {c:.0f} | {view:.2f} |")


if __name__ == "__main__":
    main()
