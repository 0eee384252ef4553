"""Grasp accuracy of a trained GCBC policy on held-out pairs, per task, before and after correction:

    ms-graspcorrect-evaluate-gcbc --checkpoint runs/gcbc_cpu/checkpoint.pt --data data/pairs \\
        --out docs/results/gcbc --name cpu_real

Held-out = the seeds of the checkpoint's split (seed % test_every == test_every - 1), never seen
in training. Writes <out>/<name>.json and <out>/<name>.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
import tyro

from ms_graspcorrect.cli.errors import guarded


@dataclass
class Args:
    checkpoint: Path
    """A checkpoint.pt written by ms-graspcorrect-train-gcbc."""
    data: tuple[Path, ...] = (Path("data/pairs"),)
    """Pair chunks, task folders or dataset roots."""
    out: Path = Path("results/gcbc")
    """Folder for the results (created)."""
    name: str = "eval"
    """Results are <out>/<name>.json and .md."""
    tasks: tuple[str, ...] | None = None
    goal: Literal["real", "composed"] | None = None
    """Goal images at test time (default: what the policy was trained on)."""
    goal_files: tuple[Path, ...] = ()
    """Composed-goal files (training.compose_goals) for goal='composed' when the chunks have none."""
    num_samples: int = 8
    """Reverse chains averaged per correction."""
    deterministic: bool = False
    """Start from x_T = 0 and add no noise (one chain)."""
    split: Literal["test", "train", "all"] = "test"
    geometric: bool = False
    """Also score the geometric route on the same pairs (the detector on each pair's o_t(g)-W; the
    pose whose pads sit on its contacts): the comparison GCBC has to beat."""
    threads: int | None = None


def run(argv: list[str] | None = None) -> dict:
    """The command with its result returned (for scripts and tests); ``main`` is the console entry."""
    args = tyro.cli(Args, args=argv)
    from ms_graspcorrect.training import grasp_accuracy as ev
    from ms_graspcorrect.training.data import PairDataset
    from ms_graspcorrect.training.trainer import load_policy

    if args.threads:
        torch.set_num_threads(args.threads)
    policy = load_policy(args.checkpoint)
    cfg = policy.config
    data = PairDataset.load(list(args.data), goal=args.goal or cfg.goal, image_size=cfg.model.image_size, goal_files=list(args.goal_files) or None,
                            tasks=args.tasks)
    train, test = data.split(cfg.test_every)
    subset = {"test": test, "train": train, "all": data}[args.split]
    geometric, failed = None, []
    if args.geometric:
        from ms_graspcorrect.training.geometric_baseline import geometric_actions

        keys = list(zip(subset.tasks.tolist(), subset.seeds.tolist()))
        poses, failed = geometric_actions(list(args.data), set(keys))
        geometric = torch.stack([torch.as_tensor(poses[k], dtype=torch.float32) for k in keys])
    result = ev.evaluate(policy, subset, num_samples=args.num_samples, deterministic=args.deterministic,
                         geometric=geometric)
    result.update(checkpoint=str(args.checkpoint), split=args.split, goal=data.goal)
    if args.geometric:
        result["geometric_detection_failed"] = [dict(task=t, seed=s, reason=r) for t, s, r in failed]
    table = ev.write(result, args.out, args.name, title=f"{args.name}: {args.split} split, goal={data.goal}")
    print(table)
    return result


main = guarded(run)


if __name__ == "__main__":
    main()
