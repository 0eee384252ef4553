"""The main job: run every task's scripted expert, clean and with grasp noise, and draw each task.

    ms-graspcorrect-demo --out results/demo

Prints a success table (clean vs. default grasp noise) and writes ``<task>.png`` per task. Needs
no network and no API key. (The end-to-end correction demo replaces this once the correction
hook lands.)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

from ms_graspcorrect import expert_eval
from ms_graspcorrect.envs import STOCK_TASK_IDS
from ms_graspcorrect.tasks import TASK_IDS
from ms_graspcorrect.visualize import save_png, task_figure


@dataclass
class Args:
    out: Path = Path("results/demo")
    """Output folder: pictures, episodes.jsonl, summary.md."""
    seeds: int = 5
    """Seeds per task and noise level."""
    tasks: tuple[str, ...] = TASK_IDS + STOCK_TASK_IDS
    """Tasks to run."""
    pictures: bool = True
    """Draw a picture of each task (about 10 s each on a CPU)."""


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.pictures:
        for task in args.tasks:
            path = args.out / f"{task}.png"
            save_png(path, task_figure(task, seed=0))
            print(f"wrote {path}")
    jobs = expert_eval.jobs(args.tasks, (0.0, 1.0), range(args.seeds))
    summary = expert_eval.summarize(expert_eval.run(jobs, args.out))
    table = expert_eval.markdown_table(summary)
    (args.out / "summary.md").write_text(table + "\n")
    print("\nScripted experts: success without (x0) and with (x1) the default grasp noise")
    print(table)


if __name__ == "__main__":
    main()
