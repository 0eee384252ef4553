"""Speed of the tasks and their experts on this machine: a table, no assertions.

    .venv/bin/python benchmarks/expert_speed.py [--episodes 5] [--camera-steps 20]

Columns: seconds per clean expert episode without cameras (target <= 3 s), env steps per second
with obs_mode="state", and with both 128x128 cameras rendering rgb+depth+segmentation each step.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ms_graspcorrect.baselines import ScriptedExpert
from ms_graspcorrect.envs import STOCK_TASK_IDS, make_env
from ms_graspcorrect.tasks import TASK_IDS


def steps_per_second(env, expert: ScriptedExpert, seed: int, max_steps: int) -> float:
    env.reset(seed=seed)
    expert.reset(seed)
    n = min(max_steps, expert.horizon)
    start = time.perf_counter()
    for _ in range(n):
        env.step(expert.act())
    return n / (time.perf_counter() - start)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--camera-steps", type=int, default=20)
    ap.add_argument("--tasks", nargs="*", default=list(TASK_IDS + STOCK_TASK_IDS))
    args = ap.parse_args()
    rows = []
    for task in args.tasks:
        env = make_env(task)
        expert = ScriptedExpert(env)
        expert.run_episode(0)  # warm-up
        secs = [expert.run_episode(s).seconds for s in range(1, args.episodes + 1)]
        state_sps = steps_per_second(env, expert, 0, 10_000)
        env.close()
        cam_env = make_env(task, obs_mode="rgb+depth+segmentation")
        cam_expert = ScriptedExpert(cam_env)
        steps_per_second(cam_env, cam_expert, 0, 2)  # shader compilation
        cam_sps = steps_per_second(cam_env, cam_expert, 0, args.camera_steps)
        cam_env.close()
        rows.append((task, np.mean(secs), np.max(secs), expert.horizon, state_sps, cam_sps))
        print(f"done {task}", flush=True)
    print("\n| task | s/episode (mean) | s/episode (max) | steps/episode | steps/s, state | steps/s, 2 cameras |")
    print("|---|---|---|---|---|---|")
    for task, mean, mx, h, s, c in rows:
        print(f"| {task} | {mean:.2f} | {mx:.2f} | {h} | {s:.0f} | {c:.1f} |")


if __name__ == "__main__":
    main()
