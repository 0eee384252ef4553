"""Memory of one GraspCorrect hook over many corrected episodes: a table, no assertions.

    .venv/bin/python benchmarks/hook_memory.py [--episodes 200] [--every 25] [--task StackBlocks-v1]
                                               [--max-records 100 | --unbounded] [--keep-images]

One env and one blocking hook (``CorrectionConfig(blocking=True)``, goal images composed) for the
whole run; each episode is the noisy scripted expert's (seeds from ``--first-seed``) up to two
steps after its grasp moment, so that the hook fires, corrects (or keeps the grasp) and logs one
record, and nothing else is simulated. Every ``--every`` episodes it prints the process's
resident memory (VmRSS from /proc/self/status, after ``gc.collect()``), its growth since the first
episode, the peak (``ru_maxrss``), how many records the hook holds (``len(hook.records)``, capped
by ``CorrectionConfig.max_records``) and the outcomes so far. About 1 s an episode on
StackBlocks-v1 on this CPU: the default 200 take 3-4 minutes.
"""

from __future__ import annotations

import argparse
import gc
import resource
import time
from collections import Counter

from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.correction import CorrectionConfig, GraspCorrect
from ms_graspcorrect.envs import make_env


def rss_mib() -> float:
    """The process's resident set size now (MiB)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def episode(env, hook, seed: int) -> list[str]:
    """The expert's episode through the hook up to just after its grasp moment: the outcomes logged."""
    expert = ScriptedExpert(env, noise=GraspNoise())
    hook.reset(seed=seed)
    expert.reset(seed)
    outcomes = []
    for _ in range(expert.grasp_step + 2):  # the blocking step that triggers runs the whole re-grasp
        _, _, _, _, info = hook.step(expert.act())
        outcomes += [r["outcome"] for r in info.get("graspcorrect", []) if r["outcome"] != "pending"]
    return outcomes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--every", type=int, default=25, help="print a row every this many episodes")
    ap.add_argument("--task", default="StackBlocks-v1")
    ap.add_argument("--first-seed", type=int, default=0)
    cap = ap.add_mutually_exclusive_group()
    cap.add_argument("--max-records", type=int, default=CorrectionConfig().max_records)
    cap.add_argument("--unbounded", action="store_true", help="max_records=None: keep every record")
    ap.add_argument("--keep-images", action="store_true", help="keep the stage images in the records too")
    args = ap.parse_args()

    env = make_env(args.task, max_episode_steps=400)
    config = CorrectionConfig(blocking=True, max_records=None if args.unbounded else args.max_records,
                              keep_images=args.keep_images)
    hook = GraspCorrect(env, config)
    outcomes: Counter = Counter()
    t0 = time.perf_counter()
    print(f"{args.task}, {args.episodes} episodes through one hook; max_records={config.max_records}, "
          f"keep_images={config.keep_images}", flush=True)
    print("| episodes | records held | corrected | kept / other | RSS MiB | growth since episode 1 MiB | peak MiB | s |")
    print("|---|---|---|---|---|---|---|---|", flush=True)
    base = None
    for i in range(args.episodes):
        outcomes.update(episode(env, hook, args.first_seed + i))
        n = i + 1
        if n == 1 or n % args.every == 0 or n == args.episodes:
            gc.collect()
            rss = rss_mib()
            base = rss if base is None else base
            other = sum(v for k, v in outcomes.items() if k != "corrected")
            print(f"| {n} | {len(hook.records)} | {outcomes['corrected']} | {other} | {rss:.1f} | {rss - base:+.1f} | "
                  f"{peak_mib():.1f} | {time.perf_counter() - t0:.0f} |", flush=True)
    hook.close()
    env.close()
    print(f"\noutcomes: {dict(outcomes)}")


if __name__ == "__main__":
    main()
