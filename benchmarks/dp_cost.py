"""Cost of the Diffusion Policy per control step on this CPU, alone and under the hook: a table,
no assertions.

    .venv/bin/python benchmarks/dp_cost.py results/dp/PickCube-v1/dp.pt [--episodes 3] [--steps 120]

Per step of an episode (the first ``--steps`` steps, seeds 0 ..): the policy's ``act`` (a DDIM
sample of 10 denoising steps every 8th step, the queue otherwise), the env step through the bare
env, and the env step through the hook (``CorrectionConfig()``, the defaults; its corrections'
time included where it fires). Medians over steps, and the mean, since sampling steps dominate.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from ms_graspcorrect.baselines.diffusion_policy import DiffusionPolicy
from ms_graspcorrect.correction import CorrectionConfig, GraspCorrect
from ms_graspcorrect.envs import make_env


def run(env, stepper, policy, seed: int, steps: int) -> tuple[list[float], list[float]]:
    obs, _ = stepper.reset(seed=seed)
    policy.reset(seed)
    act_ms, step_ms, a = [], [], None
    hooked = stepper is not env
    for _ in range(steps):
        t0 = time.perf_counter()
        if not hooked or not stepper.correcting.any():  # while the hook corrects, resend the last action
            a = policy.act(obs)
        t1 = time.perf_counter()
        obs, _, _, _, _ = stepper.step(a)
        t2 = time.perf_counter()
        act_ms.append((t1 - t0) * 1000)
        step_ms.append((t2 - t1) * 1000)
    return act_ms, step_ms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--steps", type=int, default=120)
    args = ap.parse_args()
    torch.set_num_threads(1)
    ck = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    env = make_env(ck["env_id"], control_mode=ck["control_mode"], render=True)
    policy = DiffusionPolicy.load(args.checkpoint, env)
    hook = GraspCorrect(env, CorrectionConfig())
    rows = {}
    for name, stepper in (("without the hook", env), ("with the hook", hook)):
        acts, steps = [], []
        for seed in range(args.episodes):
            a, s = run(env, stepper, policy, seed, args.steps)
            acts += a
            steps += s
        rows[name] = (acts, steps)
    print(f"{ck['env_id']}, {ck['control_mode']}, {args.episodes} episodes x {args.steps} steps, 1 thread\n")
    print("| | policy act, median ms | policy act, mean ms | env step, median ms | env step, mean ms | total per step, mean ms |")
    print("|---|---|---|---|---|---|")
    for name, (acts, steps) in rows.items():
        print(f"| {name} | {np.median(acts):.1f} | {np.mean(acts):.1f} | {np.median(steps):.1f} | {np.mean(steps):.1f} | "
              f"{np.mean(acts) + np.mean(steps):.1f} |")


if __name__ == "__main__":
    main()
