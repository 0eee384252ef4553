"""Every input of a with/without evaluation, checked before it builds an env or writes a file.

:func:`check_evaluation` raises ``ValueError`` / ``FileNotFoundError`` with the flag and the value
named (the command-line tools print it as one line and exit with status 2,
:mod:`ms_graspcorrect.cli.errors`): the task ids, the control mode (the Panda's controllers, read
from ManiSkill's agent class), the seed sets and episode counts (ManiSkill seeds lie in
[0, 2**32)), each condition and what it needs (a GCBC checkpoint, read whole: a truncated one is
named here, not after the first condition's episodes), the policies and the grasp priors."""

from __future__ import annotations

from pathlib import Path

SEED_LIMIT = 2 ** 32  # ManiSkill (NumPy) seeds lie in [0, 2**32)


def control_modes() -> tuple[str, ...]:
    """The controllers of the Panda with the hand camera (``panda_wristcam``), as ManiSkill defines them."""
    from mani_skill.agents.robots.panda.panda_wristcam import PandaWristCam

    return tuple(sorted(PandaWristCam._controller_configs.fget(PandaWristCam)))


def check_counts(seed_sets: int, episodes: int, first_seed_set: int, videos: int = 0) -> None:
    """``--seed-sets``, ``--episodes``, ``--first-seed-set`` and ``--videos`` in range."""
    if seed_sets < 1:
        raise ValueError(f"--seed-sets must be at least 1; got {seed_sets}")
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1; got {episodes}")
    if first_seed_set < 0 or 1000 * (first_seed_set + seed_sets - 1) + episodes - 1 >= SEED_LIMIT:
        raise ValueError(f"--first-seed-set must be at least 0 and its seeds (1000 x set + episode) under 2**32; "
                         f"got {first_seed_set}")
    if videos < 0:
        raise ValueError(f"--videos must be at least 0; got {videos}")


def check_checkpoint(path: str | Path | None) -> None:
    """A GCBC checkpoint (``None``: the shipped one) that exists and reads whole."""
    from ms_graspcorrect.gcbc.checkpoint import read_checkpoint
    from ms_graspcorrect.weights import default_gcbc_checkpoint

    read_checkpoint(Path(path) if path is not None else default_gcbc_checkpoint())


def check_evaluation(tasks, policies, conditions, seed_sets: int, episodes: int, first_seed_set: int = 0,
                     control_mode: str = "pd_joint_pos", checkpoint: str | None = None,
                     policy_dir: str = "results/policies", grasp_prior: str | None = None, videos: int = 0) -> None:
    """Raise for the first bad input (see the module docstring); nothing is built or written."""
    from ms_graspcorrect.baselines.policies import check_policy_spec
    from ms_graspcorrect.correction.grasp_prior import resolve_prior
    from ms_graspcorrect.envs import check_task
    from ms_graspcorrect.evaluation.conditions import condition_config

    for name, values in (("--tasks", tasks), ("--policies", policies), ("--conditions", conditions)):
        if not values:
            raise ValueError(f"{name} names none")
    check_counts(seed_sets, episodes, first_seed_set, videos)
    modes = control_modes()
    if control_mode not in modes:
        raise ValueError(f"--control-mode {control_mode!r} is not one of the Panda's: {', '.join(modes)}")
    for task in tasks:
        check_task(task)
    gcbc = False
    for cond in conditions:
        cfg = condition_config(cond, checkpoint)  # an unknown condition is named here
        if cfg is not None:
            gcbc |= cfg.route == "gcbc"
            for task in tasks:
                resolve_prior(cfg.grasp_prior if grasp_prior is None else str(grasp_prior), task)
    if gcbc:
        check_checkpoint(checkpoint)
    for task in tasks:
        for pol in policies:
            check_policy_spec(pol, task, policy_dir)
