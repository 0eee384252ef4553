"""Train the GCBC correction policy on generated pairs (one process, or DDP under torchrun):

    ms-graspcorrect-train-gcbc --data data/pairs --out runs/gcbc_cpu --preset cpu
    ms-graspcorrect-train-gcbc --data data/pairs --out runs/gcbc_cpu --preset cpu --resume
    torchrun --nproc_per_node 8 -m ms_graspcorrect.cli.train_gcbc --data data/pairs --out runs/gcbc --preset paper

Writes <out>/checkpoint.pt (weights, normaliser, config, optimiser, scheduler, step, RNG states),
<out>/train_log.jsonl, <out>/config.json and <out>/run.json (what a resume must match); with
--evaluate also <out>/eval.{json,md} on the held-out seeds. A folder that already holds a run is
refused unless --resume (same config and data) or --overwrite (delete the old run first).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
import tyro

from ms_graspcorrect.cli.errors import guarded
from ms_graspcorrect.gcbc.config import PRESETS, replace


@dataclass
class Args:
    data: tuple[Path, ...] = (Path("data/pairs"),)
    """Pair chunks, task folders or dataset roots."""
    out: Path = Path("runs/gcbc")
    """Run folder (checkpoint.pt, train_log.jsonl, config.json)."""
    preset: Literal["cpu", "paper"] = "cpu"
    """'paper': appendix A.2's settings; 'cpu': sized for one CPU core (docs/gcbc.md)."""
    tasks: tuple[str, ...] | None = None
    """Train on these tasks only (default: every task in the data)."""
    steps: int | None = None
    """Override the preset's number of optimiser steps."""
    batch_size: int | None = None
    """Override the preset's global batch size."""
    lam: float | None = None
    """Override lambda, the weight of the position term of the loss (paper: 0.2)."""
    lr: float | None = None
    """Override the preset's learning rate (Adam)."""
    warmup_steps: int | None = None
    """Override the preset's linear warm-up steps."""
    lr_schedule: Literal["constant", "cosine"] | None = None
    """After the warm-up: constant (the paper; the presets) or cosine decay to 0 at --steps."""
    goal: Literal["real", "composed"] = "real"
    """Goal images: the clean episode's frame, or the pairs' goal_composed dataset."""
    goal_files: tuple[Path, ...] = ()
    """Composed-goal files (training.compose_goals) for goal='composed' when the chunks have none."""
    action: Literal["relative", "absolute"] | None = None
    """Override the diffused action parameterisation."""
    reverse_pairs: bool | None = None
    """Override: also train on reversed pairs."""
    seed: int | None = None
    """Override the training seed (batches, augmentation and diffusion noise)."""
    resume: bool = False
    """Continue from <out>/checkpoint.pt if it exists (same config and data; only steps may differ)."""
    overwrite: bool = False
    """Delete the run already in <out> (checkpoint.pt, train_log.jsonl, config.json, run.json, eval.*) first."""
    time_limit_min: float | None = None
    """Stop (with a checkpoint) after this many minutes of training."""
    threads: int | None = None
    """torch threads per process."""
    device: str | None = None
    """Default: cuda if available, else cpu."""
    evaluate: bool = True
    """Evaluate on the held-out seeds after training (rank 0)."""
    eval_samples: int = 8
    """Reverse chains averaged per correction at evaluation."""
    quiet: bool = False
    """No progress bar."""


def build_config(args: Args):
    cfg = PRESETS[args.preset]()
    over = {k: getattr(args, k) for k in ("steps", "batch_size", "lam", "lr", "warmup_steps", "lr_schedule",
                                        "reverse_pairs", "seed")
            if getattr(args, k) is not None}
    cfg = replace(cfg, goal=args.goal, **over)
    if args.action is not None:
        cfg = replace(cfg, model=replace(cfg.model, action=args.action))
    return cfg


def run(argv: list[str] | None = None) -> dict:
    """The command with its result returned (for scripts and tests); ``main`` is the console entry."""
    args = tyro.cli(Args, args=argv)
    from ms_graspcorrect.training import grasp_accuracy as ev
    from ms_graspcorrect.training.data import PairDataset
    from ms_graspcorrect.training.trainer import check_run_folder, train

    if args.resume and args.overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    for path in args.data:  # every input checked before the data load and before any file
        if not path.exists():
            raise FileNotFoundError(f"--data {path}: no such file or folder")
    for name in ("steps", "batch_size", "warmup_steps", "threads", "time_limit_min", "lr"):
        value = getattr(args, name)
        if value is not None and not (value > 0 or (name == "warmup_steps" and value == 0)):
            raise ValueError(f"--{name.replace('_', '-')} must be {'>= 0' if name == 'warmup_steps' else '> 0'}; got {value}")
    if args.eval_samples < 1:
        raise ValueError(f"--eval-samples must be at least 1; got {args.eval_samples}")
    check_run_folder(args.out, args.resume, args.overwrite)  # before the data load
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = build_config(args)
    data = PairDataset.load(list(args.data), goal=cfg.goal, image_size=cfg.model.image_size,
                            goal_files=list(args.goal_files) or None, tasks=args.tasks)
    res = train(cfg, data, args.out, resume=args.resume, overwrite=args.overwrite, device=args.device,
                progress=not args.quiet, time_limit_s=args.time_limit_min * 60 if args.time_limit_min else None)
    policy = res.pop("policy")
    if res["rank"] == 0:
        if args.evaluate:
            _, test = data.split(cfg.test_every)
            if len(test):
                result = ev.evaluate(policy.cpu(), test, num_samples=args.eval_samples)
                result["train"] = res
                table = ev.write(result, args.out, "eval", title=f"{args.out.name} (held-out seeds)")
                print(table)
        print(json.dumps(res))
    return res


main = guarded(run, kept="the last checkpoint is kept", resume="add --resume to the same command to go on from it")


if __name__ == "__main__":
    main()
