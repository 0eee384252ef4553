"""Grasp-detection accuracy per task against the experts' reference contacts, with the paper's
Table 3 ablations (offline selector; resumable):

    ms-graspcorrect-detection --seeds 50 --out results/detection
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

from ms_graspcorrect.cli.errors import guarded
from ms_graspcorrect.envs import check_task
from ms_graspcorrect.evaluation import detection as detection_eval
from ms_graspcorrect.tasks import V2_TASK_IDS


@dataclass
class Args:
    tasks: tuple[str, ...] = V2_TASK_IDS
    """Task ids."""
    seeds: int = 50
    """Seeds 0 .. seeds-1 per task."""
    out: Path = Path("results/detection")
    """Folder for detections.jsonl, summary.md and traces/ (annotated rounds of the first seed)."""
    quiet: bool = False
    """No progress bars."""


def run(argv: list[str] | None = None) -> str:
    """The command with its result returned (for scripts and tests); ``main`` is the console entry."""
    args = tyro.cli(Args, args=argv)
    for task in args.tasks:  # every input checked before the first detection
        check_task(task)
    rows = detection_eval.evaluate(args.tasks, range(args.seeds), args.out, progress=not args.quiet)
    table = detection_eval.summary_table(rows)
    (args.out / "summary.md").write_text(table + "\n")
    print(table)
    return table


main = guarded(run)


if __name__ == "__main__":
    main()
