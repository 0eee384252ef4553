"""Any policy's episodes in ManiSkill's own trajectory format, for fitting a grasp prior
(``ms-graspcorrect-fit-prior``; :func:`ms_graspcorrect.correction.trajectory_grasps.trajectory_grasps`
reads them back)."""

from __future__ import annotations

from pathlib import Path

from .policies import load_policy


def record_demonstrations(task: str, policy_spec: str, seeds, out: str | Path, max_steps: int | None = None,
                          only_success: bool = True, progress: bool = True) -> Path:
    """Run ``policy_spec`` (see :func:`.policies.load_policy`) for
    ``seeds`` under ``RecordEpisode`` into ``<out>/<task>.h5``; failed episodes are dropped when
    ``only_success``; ``max_steps`` defaults to the task's (:func:`~ms_graspcorrect.envs.episode_steps`).
    Returns the .h5 path."""
    from mani_skill.utils.wrappers.record import RecordEpisode
    from tqdm import tqdm

    from ms_graspcorrect.envs import episode_steps, make_env

    out = Path(out)
    max_steps = episode_steps(task) if max_steps is None else max_steps
    env = make_env(task, max_episode_steps=max_steps)
    rec = RecordEpisode(env, str(out), trajectory_name=task, save_video=False, save_on_reset=False,
                        source_type="ms-graspcorrect", source_desc=f"policy {policy_spec}")
    policy = load_policy(policy_spec, env, task)
    for seed in tqdm(list(seeds), desc=f"demonstrations {task}", disable=not progress):
        obs, _ = rec.reset(seed=int(seed))
        policy.reset(int(seed))
        info = {}
        for _ in range(max_steps):
            obs, _, _, _, info = rec.step(policy.act(obs))
            if getattr(policy, "done", False):
                break
        if bool(info["success"][0]) or not only_success:
            rec.flush_trajectory(ignore_empty_transition=True)
        else:
            rec.flush_trajectory(save=False)
    rec.close()
    return out / f"{task}.h5"
