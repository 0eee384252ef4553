"""How far a noisy view's object centre lies from the exact view's, with and without pooling it
with the frames the vote reads (``wide_view.centred_with_neighbours``, docs/sensing.md, item 7).

    .venv/bin/python benchmarks/centre_pooling.py --tasks SortShape-v2 StackBlocks-v2 PlaceCups-v2 \
        --seeds 1000-1009
    .venv/bin/python benchmarks/centre_pooling.py --tasks StackCube-v1 --policy solution-high --seeds 1000-1009

Each episode runs twice with the hook, under exact and under realistic sensing, up to its first
verdict (the trigger and the policy's grasp are the same in both: the hook sees, it does not act,
before then). Where o_t(g)-W sees the object whole, the realistic frame's centre before and after
pooling is compared with the exact frame's at o_t(g)-W of the same episode (about 10 s an episode
on one core). Prints one table: mean / median / largest distance (mm) per task.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from ms_graspcorrect.baselines.policies import load_policy
from ms_graspcorrect.correction import seeing, wide_view
from ms_graspcorrect.correction.object_frame import ObjectFrame
from ms_graspcorrect.envs import episode_steps, make_env
from ms_graspcorrect.evaluation.with_without import hook_for


def seeds_arg(text: str) -> list[int]:
    a, _, b = text.partition("-")
    return list(range(int(a), int(b or a) + 1))


def centres(task: str, policy_name: str, condition: str, seeds: list[int]) -> dict[int, tuple]:
    """seed -> (o_t(g)-W's frame centre (2,), the frame the hook used's centre (2,), its views)
    of the first grasp moment's frame, where o_t(g)-W saw the object whole."""
    out, seen = {}, {}
    look_back = wide_view.look_back

    def watched(render, target_id, robot_ids, tcp, model, *a, **kw):
        frame, k = look_back(render, target_id, robot_ids, tcp, model, *a, **kw)
        if "first" not in seen and model.complete and k is None:
            seen["first"] = (ObjectFrame.from_model(model).center, frame.center, frame.views)
        return frame, k

    seeing.look_back = watched
    env = make_env(task, max_episode_steps=episode_steps(task))
    hook = hook_for(env, condition)
    policy = load_policy(policy_name, hook, task)
    try:
        for seed in seeds:
            seen.clear()
            obs, _ = hook.reset(seed=seed, options=dict(reconfigure=True))
            policy.reset(seed)
            for _ in range(episode_steps(task) + 30):
                obs, _, term, trunc, info = hook.step(torch.zeros(1, 8) if hook.correcting.any() else policy.act(obs))
                if any(r["outcome"] != "pending" for r in info.get("graspcorrect", [])) or bool(term.any() or trunc.any()):
                    break
            if "first" in seen:
                out[seed] = seen["first"]
    finally:
        hook.close()
        seeing.look_back = look_back
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["SortShape-v2"])
    ap.add_argument("--policy", default="expert")
    ap.add_argument("--seeds", type=seeds_arg, default=seeds_arg("1000-1009"))
    args = ap.parse_args()
    rows = []
    for task in args.tasks:
        exact = centres(task, args.policy, "with", args.seeds)
        noisy = centres(task, args.policy, "with-realistic", args.seeds)
        both = sorted(set(exact) & set(noisy))
        alone = [1000 * np.linalg.norm(noisy[s][0] - exact[s][1]) for s in both]
        pooled = [1000 * np.linalg.norm(noisy[s][1] - exact[s][1]) for s in both]
        views = [noisy[s][2] for s in both]
        fmt = lambda v: f"{np.mean(v):.2f} / {np.median(v):.2f} / {np.max(v):.2f}" if v else "-"  # noqa: E731
        closer = sum(p < a - 1e-9 for a, p in zip(alone, pooled))
        rows.append(f"| {task} | {len(both)} | {np.mean(views) if views else 0:.1f} | {fmt(alone)} | {fmt(pooled)} | {closer} |")
    print("| task | episodes | views pooled (mean) | o_t(g)-W alone, mm | pooled, mm | nearer pooled |")
    print("|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
