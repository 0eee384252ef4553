"""Generate the GCBC training pairs (o, a, o*, a*) per task; resumable, serial or on Ray:

    ms-graspcorrect-pairs --pairs 200 --out data/pairs
    ms-graspcorrect-pairs --ray ...                          # on a local Ray, one worker per CPU
    ms-graspcorrect-pairs --ray-address <head>:6379 ...      # on a Ray cluster (docs/ray.md)

A rerun skips the seeds already in complete chunks, so an interrupted run resumes; a chunk that
fails its read check is set aside and generated again. A rerun with other generation settings
than <out>/<task>/run.json records is refused.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import tyro

from ms_graspcorrect.baselines import GraspNoise
from ms_graspcorrect.cli.errors import guarded
from ms_graspcorrect.cli.ray_options import RayOptions
from ms_graspcorrect.envs import check_task
from ms_graspcorrect.tasks import TASK_IDS
from ms_graspcorrect.training import pairs


@dataclass
class Args(RayOptions):
    tasks: tuple[str, ...] = TASK_IDS
    """Task ids."""
    pairs: int = 200
    """Seeds seed_start .. seed_start+pairs-1 per task (the paper: 200 pairs per task). Seeds whose
    IK fails are recorded as skipped, so a task can end with a few fewer pairs."""
    seed_start: int = 0
    """First env reset seed."""
    out: Path = Path("data/pairs")
    """Dataset root: chunks go to <out>/<task>/pairs_<first>-<last>.h5 (+ .json sidecar)."""
    noise_seed: int = 0
    """Seed of the grasp noise (mixed with each episode's seed)."""
    noise_position: float = GraspNoise.position
    """Grasp noise: radius (m) of the in-plane offset disc."""
    noise_yaw_deg: float = GraspNoise.yaw_deg
    """Grasp noise: yaw bound (deg) about the approach axis."""
    noise_tilt_deg: float = GraspNoise.tilt_deg
    """Grasp noise: tilt bound (deg) of the approach axis."""
    chunk_size: int = 10
    """Pairs per chunk file; an interruption loses at most one chunk of work."""
    limit: int | None = None
    """Stop after this many new seeds per task."""
    quiet: bool = False
    """No progress bars."""


def run(argv: list[str] | None = None) -> dict:
    """The command with its result returned (for scripts and tests); ``main`` is the console entry."""
    args = tyro.cli(Args, args=argv)
    for task in args.tasks:  # every input checked before the first pair (and before any file)
        check_task(task)
    for name, value, least in (("--pairs", args.pairs, 1), ("--chunk-size", args.chunk_size, 1),
                               ("--seed-start", args.seed_start, 0), ("--noise-seed", args.noise_seed, 0)):
        if value < least:
            raise ValueError(f"{name} must be at least {least}; got {value}")
    if args.limit is not None and args.limit < 1:
        raise ValueError(f"--limit must be at least 1; got {args.limit}")
    if args.seed_start + args.pairs > 2 ** 32:
        raise ValueError(f"--seed-start + --pairs must stay under 2**32 (ManiSkill's seeds); got {args.seed_start + args.pairs}")
    noise = GraspNoise(args.noise_position, args.noise_yaw_deg, args.noise_tilt_deg)
    seeds = range(args.seed_start, args.seed_start + args.pairs)
    report = {}
    for task in args.tasks:
        st = pairs.generate(task, args.out, seeds, noise=noise, noise_seed=args.noise_seed,
                            chunk_size=args.chunk_size, limit=args.limit, progress=not args.quiet,
                            ray=args.ray_options())
        stored, skipped = pairs.done_seeds(args.out / task)
        per_seed = st.seconds_per_seed
        report[task] = dict(new_pairs=st.pairs, new_skipped=len(st.skipped), seconds=round(st.seconds, 1),
                            seconds_per_seed=None if per_seed is None else round(per_seed, 3),
                            total_pairs=len(stored), total_skipped=len(skipped))
        print(f"{task}: {json.dumps(report[task])}", flush=True)
    return report


main = guarded(run)


if __name__ == "__main__":
    main()
