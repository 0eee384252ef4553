"""Goal-image accuracy per task against the real hand-camera image at the reference grasp
(object IoU, PSNR, SSIM; each inpainting back-end; resumable), and the Figure-8-style picture:

    ms-graspcorrect-goals --seeds 50 --out results/goals
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

from ms_graspcorrect.cli.errors import guarded
from ms_graspcorrect.envs import check_task
from ms_graspcorrect.evaluation import goal as goal_eval
from ms_graspcorrect.tasks import V2_TASK_IDS


@dataclass
class Args:
    tasks: tuple[str, ...] = V2_TASK_IDS
    """Task ids."""
    seeds: int = 50
    """Seeds 0 .. seeds-1 per task."""
    out: Path = Path("results/goals")
    """Folder for goals.jsonl, summary.md, figure.png and images/ (stages of the first seed)."""
    lama_weights: Path | None = None
    """A local TorchScript LaMa file (e.g. big-lama.pt): adds the 'lama' inpainting row."""
    figure_seed: int = 1
    """Seed of the scenes drawn in figure.png."""
    quiet: bool = False
    """No progress bars."""


def run(argv: list[str] | None = None) -> str:
    """The command with its result returned (for scripts and tests); ``main`` is the console entry."""
    args = tyro.cli(Args, args=argv)
    for task in args.tasks:  # every input checked before the first seed
        check_task(task)
    rows = goal_eval.evaluate(args.tasks, range(args.seeds), args.out, lama_weights=args.lama_weights,
                              progress=not args.quiet)
    table = goal_eval.summary_table(rows)
    (args.out / "summary.md").write_text(table + "\n")
    from ms_graspcorrect.visualize import save_png

    save_png(args.out / "figure.png", goal_eval.goal_figure(args.tasks, seed=args.figure_seed))
    print(table)
    return table


main = guarded(run)


if __name__ == "__main__":
    main()
