"""What the axes test (``ObjectFrame.axes_known``, docs/hook.md) measures on the frames the hook
fits: per frame, its points' second-moment ratio, its convex hull's overlap with itself turned 90
and 180 deg, its symmetry and extents, whether the view is whole, and the verdict.

    .venv/bin/python benchmarks/frame_symmetry.py --condition with-realistic --seeds 3 1000 2008 4005

Runs SortShape-v2 (or ``--task``) with the scripted expert and the hook, and prints every frame
fitted before the episode's first verdict (about 10 s an episode on one core). On repaired views
the test is not made (the verdict column says ``True`` there by rule); docs/hook.md quotes the
overlaps these give under realistic sensing.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from ms_graspcorrect.baselines.policies import load_policy
from ms_graspcorrect.correction import object_frame
from ms_graspcorrect.envs import episode_steps, make_env
from ms_graspcorrect.evaluation.with_without import hook_for


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="SortShape-v2")
    ap.add_argument("--condition", default="with-realistic")
    ap.add_argument("--seeds", type=int, nargs="+", required=True)
    args = ap.parse_args()
    seen = []
    fit = object_frame.ObjectFrame.from_model.__func__

    def watched(cls, model, *a, **kw):
        frame = fit(cls, model, *a, **kw)
        xy = model.points[:, :2]
        if frame.period_deg is not None and len(xy) >= 10:
            ev = np.linalg.eigvalsh(np.cov((xy - xy.mean(0)).T))
            seen.append((round(float(ev[1] / max(ev[0], 1e-12)), 2), round(object_frame.rotation_overlap(xy, 90.0), 2),
                         round(object_frame.rotation_overlap(xy, 180.0), 2), frame.period_deg,
                         (frame.extents * 1000).round(1).tolist(), model.complete, model.robust, frame.axes_known))
        return frame

    object_frame.ObjectFrame.from_model = classmethod(watched)
    env = make_env(args.task, max_episode_steps=episode_steps(args.task))
    u = env.unwrapped
    hook = hook_for(env, args.condition)
    policy = load_policy("expert", hook, args.task)
    print("| seed | object | second moments | hull overlap 90 / 180 | period | extents (mm) | whole | repaired | axes known |")
    print("|---|---|---|---|---|---|---|---|---|")
    for seed in args.seeds:
        seen.clear()
        obs, _ = hook.reset(seed=seed, options=dict(reconfigure=True))
        policy.reset(seed)
        name = u.VARIATIONS[int(u.variation_index[0])] if hasattr(u, "VARIATIONS") else ""
        upto = None
        for _ in range(episode_steps(args.task) + 30):
            obs, _, term, trunc, info = hook.step(torch.zeros(1, 8) if hook.correcting.any() else policy.act(obs))
            if upto is None and any(r["outcome"] != "pending" for r in info.get("graspcorrect", [])):
                upto = len(seen)
            if bool(term.any() or trunc.any()) or upto is not None:
                break
        for iso, r90, r180, period, ext, whole, repaired, known in seen[:upto]:
            print(f"| {seed} | {name} | {iso} | {r90} / {r180} | {period} | {ext} | {whole} | {repaired} | {known} |", flush=True)
    hook.close()


if __name__ == "__main__":
    main()
