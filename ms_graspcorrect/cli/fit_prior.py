"""Fit a task's grasp prior from demonstrations (ManiSkill trajectory files), one JSON per task.

    ms-graspcorrect-fit-prior --tasks StackCube-v1 --policy expert-clean --episodes 30 --out priors/
    ms-graspcorrect-fit-prior --tasks PegInsertionSide-v1 --trajectories demos/PegInsertionSide-v1.h5 --out priors/
    ms-graspcorrect-fit-prior --tasks SortShape-v1 --policy expert --episodes 150 --outcomes --out priors/

Without ``--trajectories`` the policy's successful episodes are first recorded with ManiSkill's
``RecordEpisode`` into ``<out>/demonstrations/<task>.h5`` (seeds from ``--first-seed``), then read
back like any other trajectory file. Pass the result to the hook with
``CorrectionConfig(grasp_prior="<out>/<task>.json")``; the packaged priors
(``ms_graspcorrect/correction/priors/``) were made with the first form (docs/hook.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

from ms_graspcorrect.cli.errors import guarded


@dataclass
class Args:
    tasks: tuple[str, ...]
    """Task ids, one prior each."""
    out: Path
    """Folder for <task>.json (and demonstrations/ when they are recorded here)."""
    trajectories: tuple[Path, ...] = ()
    """ManiSkill .h5 trajectory files (with their .json), one per task in --tasks' order."""
    policy: str = "expert-clean"
    """Policy spec to record demonstrations with when no --trajectories are given."""
    episodes: int = 30
    """Episodes to record per task."""
    first_seed: int = 100000
    """First seed of the recorded episodes (away from the evaluation's 0-2999)."""
    outcomes: bool = False
    """Fit the tolerances from the episodes' outcomes (keeps failed episodes; the trajectory files'
    per-episode success is used)."""
    quiet: bool = False
    """No progress bars."""


def run(argv: list[str] | None = None) -> dict:
    args = tyro.cli(Args, args=argv)
    from ms_graspcorrect.correction.demonstrations import record_demonstrations, trajectory_grasps
    from ms_graspcorrect.correction.grasp_prior import fit_prior
    from ms_graspcorrect.envs import check_task, make_env

    for task in args.tasks:  # every input checked before the first episode
        check_task(task)
    if args.trajectories and len(args.trajectories) != len(args.tasks):
        raise ValueError(f"give one trajectory file per task: {len(args.trajectories)} files for {len(args.tasks)} tasks")
    for path in args.trajectories:
        if not path.is_file() or not path.with_suffix(".json").is_file():
            raise FileNotFoundError(f"trajectory file {path} (with {path.with_suffix('.json').name} beside it) not found")
    priors = {}
    for i, task in enumerate(args.tasks):
        if args.trajectories:
            h5, source = args.trajectories[i], str(args.trajectories[i])
        else:
            seeds = range(args.first_seed, args.first_seed + args.episodes)
            h5 = record_demonstrations(task, args.policy, seeds, args.out / "demonstrations",
                                       only_success=not args.outcomes, progress=not args.quiet)
            source = f"{args.policy}, seeds {seeds.start}-{seeds.stop - 1}, " + ("all episodes" if args.outcomes else "successful episodes")
        env = make_env(task)
        grasps = trajectory_grasps(h5, env)
        env.close()
        outcomes = None
        if args.outcomes:
            outcomes = [info["success"] for _, _, info in grasps]
            if any(o is None for o in outcomes):
                raise ValueError(f"--outcomes: {h5} does not record each episode's success")
            outcomes = [bool(o) for o in outcomes]
        prior = fit_prior([(m, tcp) for m, tcp, _ in grasps], task, source, outcomes)
        prior.save(args.out / f"{task}.json")
        priors[task] = prior
        yaw = "any" if prior.yaw is None else f"{prior.yaw[0]:.1f} ± {prior.yaw[1]:.1f} (mod {prior.yaw_period:.0f})"
        print(f"{task}: {prior.samples} grasps; yaw {yaw} deg; across {prior.across[0]:+.2f} ± {prior.across[1]:.2f}"
              f"{' (signed)' if prior.signed else ''}; along {prior.along[0]:.2f} ± {prior.along[1]:.2f} (tolerances from the {prior.tolerance_from}) -> {args.out / f'{task}.json'}")
    return priors


main = guarded(run)


if __name__ == "__main__":
    main()
