"""Cost of the GraspCorrect hook on this CPU: a table, no assertions.

    .venv/bin/python benchmarks/hook_cost.py [--seeds 3]

1. Overhead per env step when the hook does not fire, two ways: the bookkeeping it adds (snapshot,
   trigger) timed next to an env step in the same moment, which other load on the machine does not
   skew; and the expert's approach (every step before its
   grasp moment) stepped through the bare env and through the hook, same seeds, state obs, with
   each snapshot kind: packed PhysX state (``physx``, the default), ManiSkill's state dict
   (``full``) and joints only (``robot``).
2. Local compute per correction, by stage (frames = rendering o_t(g)-W from a state snapshot and
   o_t(g); detection with the offline selector; goal image; action; IK plan), from the hook's own
   records. The offline selector makes no VLM call; with a VLM the detection makes 9 calls
   (benchmarks/detection_cost.py measures its local part), whose network time adds to this.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.correction import CorrectionConfig, GraspCorrect
from ms_graspcorrect.correction.config import SNAPSHOTS
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.tasks import TASK_IDS

STAGES = ("frames", "detection", "goal", "action", "plan", "total")


def approach_ms(env, stepper, seed: int) -> float:
    expert = ScriptedExpert(env, noise=GraspNoise())
    stepper.reset(seed=seed)
    expert.reset(seed)
    n = expert.grasp_step - 1
    t0 = time.perf_counter()
    for _ in range(n):
        stepper.step(expert.act())
    return (time.perf_counter() - t0) / n * 1000


def bookkeeping_ms(task: str, n: int = 300) -> dict[str, float]:
    """Per-step costs of what the hook adds when it does not fire, next to one env step."""
    import torch

    from ms_graspcorrect.correction import GraspTrigger

    env = make_env(task)
    env.reset(seed=0)
    u = env.unwrapped
    hold = torch.cat([u.agent.robot.get_qpos()[:, :7], torch.ones(1, 1)], -1)
    trigger = GraspTrigger()

    def per_call(f):
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        return (time.perf_counter() - t0) / n * 1000

    out = dict(step=per_call(lambda: env.step(hold)), trigger=per_call(lambda: trigger.closing_open_jaws(env, hold)))
    for mode in SNAPSHOTS:  # the hook's own snapshot call, per kind (no reset: nothing is rendered)
        out[mode] = per_call(GraspCorrect(env, CorrectionConfig(snapshot=mode)).snapshots.take)
    env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    rows = []
    for task in TASK_IDS:
        env = make_env(task, max_episode_steps=400)
        hooks = {m: GraspCorrect(env, CorrectionConfig(snapshot=m)) for m in SNAPSHOTS}
        for h in hooks.values():
            h.reset(seed=0)  # the one-off shader compile happens here, outside the timing
        hook = hooks["physx"]
        bare = np.median([approach_ms(env, env, s) for s in range(args.seeds)])
        hooked = {m: np.median([approach_ms(env, h, s) for s in range(args.seeds)]) for m, h in hooks.items()}
        stages = {k: [] for k in STAGES}
        for s in range(args.seeds):
            expert = ScriptedExpert(env, noise=GraspNoise())
            hook.reset(seed=s)
            expert.reset(s)
            for _ in range(expert.horizon):
                if not hook.correcting.any():
                    a = expert.act()
                _, _, _, _, info = hook.step(a)
                for r in info.get("graspcorrect", []):
                    if r["outcome"] != "pending":
                        for k in STAGES:
                            stages[k].append(r["seconds"].get(k, np.nan))
        env.close()
        rows.append((task, bare, hooked, *(1000 * np.nanmedian(stages[k]) if stages[k] else np.nan for k in STAGES)))
        print(f"done {task}", flush=True)
    print("\n| task | env step ms | " + " | ".join(f"{m} snapshot ms" for m in SNAPSHOTS) + " | trigger, jaws commanded open, ms | "
          + " | ".join(f"overhead, {m}" for m in SNAPSHOTS) + " |")
    print("|---|---|" + "---|" * (2 * len(SNAPSHOTS) + 1))
    for task in TASK_IDS:
        m = bookkeeping_ms(task)
        print(f"| {task} | {m['step']:.2f} | " + " | ".join(f"{m[k]:.4f}" for k in SNAPSHOTS) + f" | {m['trigger']:.4f} | "
              + " | ".join(f"{100 * (m[k] + m['trigger']) / m['step']:.1f}%" for k in SNAPSHOTS) + " |")
    print("\n| task | ms/step bare | " + " | ".join(f"hooked, {m}" for m in SNAPSHOTS) + " | "
          + " | ".join(f"{k} ms" for k in STAGES) + " |")
    print("|---|---|" + "---|" * (len(SNAPSHOTS) + len(STAGES)))
    for task, b, hooked, *st in rows:
        print(f"| {task} | {b:.2f} | " + " | ".join(f"{hooked[m]:.2f} ({100 * (hooked[m] - b) / b:+.1f}%)" for m in SNAPSHOTS)
              + " | " + " | ".join(f"{x:.0f}" for x in st) + " |")


if __name__ == "__main__":
    main()
