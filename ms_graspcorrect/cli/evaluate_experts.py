"""Success of each scripted expert, clean and at several grasp-noise levels.

    ms-graspcorrect-experts --seeds 50 --noise-scales 0 0.5 1 1.5 --out results/experts

Interrupt it at any time: rerunning the same command resumes. ``--ray`` (or ``--ray-address``)
runs the episodes on Ray workers; this process alone writes the rows.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import tyro

from ms_graspcorrect.cli.errors import guarded
from ms_graspcorrect.cli.ray_options import RayOptions
from ms_graspcorrect.evaluation import expert as expert_eval
from ms_graspcorrect.envs import STOCK_TASK_IDS, check_task
from ms_graspcorrect.tasks import TASK_IDS


@dataclass
class Args(RayOptions):
    tasks: tuple[str, ...] = TASK_IDS + STOCK_TASK_IDS
    """Task ids to evaluate."""
    seeds: int = 50
    """Number of placement seeds per task and noise level."""
    first_seed: int = 0
    """Seeds are first_seed .. first_seed + seeds - 1."""
    noise_scales: tuple[float, ...] = (0.0, 0.5, 1.0, 1.5)
    """Multiples of the default GraspNoise (0 = the clean expert)."""
    out: Path = Path("results/experts")
    """Folder for episodes.jsonl, summary.json and summary.md."""
    fresh_scene: bool = False
    """Rebuild the scene before each episode (outcomes independent of episode order; a rebuild
    costs about a second)."""
    quiet: bool = False
    """No progress bar."""


def run(argv: list[str] | None = None) -> dict:
    """The command with its result returned (for scripts and tests); ``main`` is the console entry."""
    args = tyro.cli(Args, args=argv)
    for task in args.tasks:  # every input checked before the first episode
        check_task(task)
    jobs = expert_eval.jobs(args.tasks, args.noise_scales, range(args.first_seed, args.first_seed + args.seeds))
    results = expert_eval.run(jobs, args.out, progress=not args.quiet, fresh_scene=args.fresh_scene,
                              ray=args.ray_options())
    summary = expert_eval.summarize(results)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    table = expert_eval.markdown_table(summary) + "\n\n" + expert_eval.failure_table(results)
    (args.out / "summary.md").write_text(table + "\n")
    print(table)
    return summary


main = guarded(run)


if __name__ == "__main__":
    main()
