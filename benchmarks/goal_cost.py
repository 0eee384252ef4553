"""Cost of composing one goal image on this CPU, by stage: a table, no assertions.

    .venv/bin/python benchmarks/goal_cost.py [--seeds 3] [--repeats 5]

For each task and composer configuration, the median over seeds x repeats of the time per goal
image at the hand camera's resolution (128 x 128), split into the composer's stages (checks and
back-projection, inpainting, background motion, object warp, blend). Rendering the input frames
is not included (it is the simulator's cost, ~0.2-0.5 s a frame on this CPU).
"""

from __future__ import annotations

import argparse

import numpy as np

from ms_graspcorrect.baselines import GraspNoise
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.goal import GoalComposer
from ms_graspcorrect.evaluation.goal import CONFIGS, compose_case, ground_truth_case
from ms_graspcorrect.tasks import TASK_IDS

STAGES = ("checks", "inpaint", "background_motion", "object", "blend", "total")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    composers = {name: GoalComposer(cfg) for name, cfg in CONFIGS.items()}
    rows = []
    for task in TASK_IDS:
        env = make_env(task)
        cases = [ground_truth_case(env, task, s, GraspNoise()) for s in range(args.seeds)]
        env.close()
        h, w = cases[0].noisy.frame.rgb.shape[1:3]
        for name, composer in composers.items():
            times = {k: [] for k in STAGES}
            for case in cases:
                for _ in range(args.repeats):
                    goal = compose_case(case, composer)
                    for k in STAGES:
                        times[k].append(goal.seconds.get(k, np.nan))
            rows.append((task, name, f"{w}x{h}", *(1000 * np.nanmedian(times[k]) for k in STAGES)))
        print(f"done {task}", flush=True)
    print("\n| task | config | image | " + " | ".join(f"{k} ms" for k in STAGES) + " |")
    print("|---|---|---|" + "---|" * len(STAGES))
    for task, name, size, *ms in rows:
        print(f"| {task} | {name} | {size} | " + " | ".join(f"{m:.1f}" for m in ms) + " |")


if __name__ == "__main__":
    main()
