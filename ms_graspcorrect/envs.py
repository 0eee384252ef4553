"""Making the environments this package evaluates, with the settings the experts need."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import gymnasium as gym

from ms_graspcorrect.tasks import TASK_IDS, V2_TASK_IDS
from ms_graspcorrect.tasks.stock import STOCK_TASK_IDS  # noqa: F401 (its home is the stock tasks' facts)
#: Control steps an episode runs at least (a single-grasp expert plan takes 90-250).
MAX_STEPS = 300


def episode_steps(task: str) -> int:
    """Control steps an episode of ``task`` may run: :data:`MAX_STEPS`, or the task's registered
    limit where that is longer (a task of several grasps, like PlaceCups-v2's three mugs)."""
    return max(MAX_STEPS, int(gym.spec(task).max_episode_steps or 0))


def task_grasps(task: str) -> int:
    """The most grasps an episode of ``task`` needs (its env class's ``MAX_GRASPS``; 1 if unset)."""
    from mani_skill.utils.registration import REGISTERED_ENVS

    entry = REGISTERED_ENVS.get(task)
    return int(getattr(entry.cls, "MAX_GRASPS", 1)) if entry is not None else 1


def check_single_grasp(task: str) -> None:
    """Raise ``ValueError`` for a task of several grasps, which a policy that learns one grasp's
    demonstrations (the keyframe and BC baselines) cannot learn yet."""
    if task_grasps(task) > 1:
        raise ValueError(f"{task} needs up to {task_grasps(task)} grasps; this policy learns one grasp's demonstrations "
                         f"(tasks of several grasps are not supported yet)")


def prepare_runtime() -> None:
    """Point the Vulkan loader at a writable runtime dir (silences loader warnings headless)."""
    if not os.environ.get("XDG_RUNTIME_DIR"):
        path = Path("/tmp") / f"ms-graspcorrect-xdg-{os.getuid()}"
        path.mkdir(mode=0o700, exist_ok=True)
        os.environ["XDG_RUNTIME_DIR"] = str(path)


def check_task(task: str) -> None:
    """Raise ``ValueError`` for a task id :func:`make_env` does not know."""
    known = TASK_IDS + V2_TASK_IDS + STOCK_TASK_IDS
    if task not in known:
        raise ValueError(f"Unknown task {task!r}. Available: {', '.join(known)}.")


def make_env(task: str, obs_mode: str = "state", render: bool = False, num_envs: int = 1, **kwargs) -> gym.Env:
    """A CPU-simulated env for ``task`` with joint-position control, as the experts drive it.

    Args:
        task: one of :data:`TASK_IDS`, :data:`V2_TASK_IDS` or :data:`STOCK_TASK_IDS`.
        obs_mode: ManiSkill observation mode; ``"state"`` renders nothing and is ~50x faster.
        render: also set ``render_mode="rgb_array"`` for pictures and videos.
        num_envs: parallel envs; more than 1 needs ``sim_backend="physx_cuda"`` (a GPU): ManiSkill's
            CPU simulation runs one (``ValueError`` here, before anything is built).
        kwargs: passed to ``gym.make`` (they override the defaults here).
    """
    check_task(task)
    backend = kwargs.get("sim_backend", "cpu")
    if num_envs > 1 and backend in ("cpu", "physx_cpu"):
        raise ValueError(f"num_envs={num_envs} needs ManiSkill's GPU simulation (sim_backend='physx_cuda'); its CPU "
                         "simulation runs one env per process: use num_envs=1 (and one process per core, e.g. the "
                         "evaluation's --ray-workers)")
    prepare_runtime()
    options = dict(
        obs_mode=obs_mode,
        control_mode="pd_joint_pos",
        robot_uids="panda_wristcam",
        sim_backend=kwargs.pop("sim_backend", "cpu"),
        num_envs=num_envs,
        max_episode_steps=episode_steps(task),
        render_mode="rgb_array" if render else None,
    )
    options.update(kwargs)
    with warnings.catch_warnings():
        # gymnasium calls a -v1 id "out of date" once a -v2 is registered; here both are current
        # (Table 1 stays on the v1 tasks until every v2 exists, docs/tasks.md).
        warnings.filterwarnings("ignore", message=".*is out of date.*")
        return gym.make(task, **options)
