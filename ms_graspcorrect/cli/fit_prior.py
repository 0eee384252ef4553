"""Fit a task's grasp prior from demonstrations (ManiSkill trajectory files), one JSON per task.

    ms-graspcorrect-fit-prior --tasks StackCube-v1 --policy expert-clean --episodes 30 --out priors/
    ms-graspcorrect-fit-prior --tasks PegInsertionSide-v1 --trajectories demos/PegInsertionSide-v1.h5 --out priors/
    ms-graspcorrect-fit-prior --tasks PegInsertionSide-v1 --policy my_policies:make --outcomes --episodes 150 --out priors/

Without ``--trajectories`` each ``--policy`` (any spec ``ms-graspcorrect-evaluate`` takes,
``module:factory`` included) is first recorded for ``--episodes`` episodes with ManiSkill's
``RecordEpisode`` into ``<out>/demonstrations/<policy>/<task>.h5`` (seeds from ``--first-seed``,
the next policy 10,000 seeds further), then read back like any other trajectory file; with
``--outcomes`` failed episodes are kept too. With ``--outcomes`` the prior also gets a **success
model** fitted from the labelled attempts (:mod:`ms_graspcorrect.correction.success_model`): the
gate then keeps a stable grasp only where the task is predicted to succeed from it. Pass the result
to the hook with ``CorrectionConfig(grasp_prior="<out>/<task>.json")`` or to the evaluation with
``--grasp-prior <out>`` (docs/hook.md says when to fit your own).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import tyro

from ms_graspcorrect.cli.errors import guarded

#: Seeds between the first episodes of two policies recorded in one run.
POLICY_SEED_STRIDE = 10_000


@dataclass
class Args:
    tasks: tuple[str, ...]
    """Task ids, one prior each."""
    out: Path
    """Folder for <task>.json (and demonstrations/ when they are recorded here)."""
    trajectories: tuple[Path, ...] = ()
    """ManiSkill .h5 trajectory files (with their .json): one per task in --tasks' order, or, for one
    task, as many as you like (read together)."""
    policy: tuple[str, ...] = ("expert-clean",)
    """Policy specs to record demonstrations with when no --trajectories are given (each records
    --episodes episodes per task)."""
    episodes: int = 30
    """Episodes to record per task and policy."""
    first_seed: int = 100000
    """First seed of the recorded episodes (away from the evaluation's 0-2999)."""
    outcomes: bool = False
    """Keep failed episodes and fit a success model from the outcomes (needs successes and failures;
    the trajectory files' per-episode success is used)."""
    quiet: bool = False
    """No progress bars."""


def _folder_name(spec: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", spec).strip("_") or "policy"


def _check(args: Args) -> None:
    """Every input checked before the first episode."""
    from ms_graspcorrect.baselines.policies import check_policy_spec
    from ms_graspcorrect.envs import check_task

    for task in args.tasks:
        check_task(task)
    if args.episodes < 1:
        raise ValueError(f"--episodes must be at least 1; got {args.episodes}")
    if args.first_seed < 0 or args.first_seed + len(args.policy) * POLICY_SEED_STRIDE >= 2 ** 32:
        raise ValueError(f"--first-seed must be between 0 and 2**32 - 1 for every policy's seeds; got {args.first_seed}")
    if args.trajectories:
        if len(args.tasks) > 1 and len(args.trajectories) != len(args.tasks):
            raise ValueError(f"give one trajectory file per task: {len(args.trajectories)} files for {len(args.tasks)} tasks")
        for path in args.trajectories:
            if not path.is_file() or not path.with_suffix(".json").is_file():
                raise FileNotFoundError(f"trajectory file {path} (with {path.with_suffix('.json').name} beside it) not found")
            if path.stat().st_size == 0 or path.with_suffix(".json").stat().st_size == 0:
                raise ValueError(f"trajectory file {path} or its .json is empty")
    else:
        for task in args.tasks:
            for spec in args.policy:
                check_policy_spec(spec, task)


def run(argv: list[str] | None = None) -> dict:
    args = tyro.cli(Args, args=argv)
    _check(args)
    from ms_graspcorrect.baselines.policy_recordings import record_demonstrations
    from ms_graspcorrect.correction.trajectory_grasps import trajectory_grasps
    from ms_graspcorrect.correction.grasp_prior import fit_prior
    from ms_graspcorrect.correction.labelled_attempts import demonstration, fit_with_outcomes
    from ms_graspcorrect.envs import make_env

    priors = {}
    for i, task in enumerate(args.tasks):
        if args.trajectories:
            files = list(args.trajectories) if len(args.tasks) == 1 else [args.trajectories[i]]
            source = ", ".join(map(str, files))
        else:
            files, parts = [], []
            for j, spec in enumerate(args.policy):
                first = args.first_seed + j * POLICY_SEED_STRIDE
                seeds = range(first, first + args.episodes)
                folder = args.out / "demonstrations" / (_folder_name(spec) if len(args.policy) > 1 else "")
                files.append(record_demonstrations(task, spec, seeds, folder, only_success=not args.outcomes,
                                                   progress=not args.quiet))
                parts.append(f"{spec}, seeds {seeds.start}-{seeds.stop - 1}")
            source = "; ".join(parts) + (", all episodes" if args.outcomes else ", successful episodes")
        env = make_env(task)
        try:
            grasps = [g for f in files for g in trajectory_grasps(f, env, progress=not args.quiet)]
        except OSError as e:
            raise ValueError(f"cannot read the trajectory files {source}: {e}") from e
        finally:
            env.close()
        if args.outcomes:
            prior = fit_with_outcomes(grasps, task, source)
        else:
            prior = fit_prior([demonstration(g) for g in grasps], task, source)
        prior.save(args.out / f"{task}.json")
        priors[task] = prior
        yaw = "any" if prior.yaw is None else f"{prior.yaw[0]:.1f} ± {prior.yaw[1]:.1f} (mod {prior.yaw_period:.0f})"
        line = (f"{task}: {prior.samples} grasps; yaw {yaw} deg; across {prior.across[0]:+.2f} ± {prior.across[1]:.2f}"
                f"{' (signed)' if prior.signed else ''}; along {prior.along[0]:.2f} ± {prior.along[1]:.2f}")
        if prior.success:
            model = prior.success_model
            peak = ", ".join(f"{k} {v:.3g}" for k, v in model.peak().items())
            line += f"; success model on {model.attempts} stable attempts ({model.successes} succeeded): best {model.best:.2f} at {peak}"
        elif "success_model" in prior.notes:
            line += f"; no success model ({prior.notes['success_model']})"
        print(f"{line} -> {args.out / f'{task}.json'}")
    return priors


main = guarded(run)


if __name__ == "__main__":
    main()
