"""Many envs under the hook on the CPU: a gymnasium vector env of hooked single-env CPU sims.

ManiSkill's CPU backend runs one env per sim (``num_envs > 1`` needs the GPU backend, where one
:class:`GraspCorrect` wraps the whole batch and its IK is batched over envs). On the CPU,
ManiSkill's advice is gymnasium's vector API; here each sub-env is its own hooked sim, so every
env triggers, corrects and hands back on its own::

    envs = make_vector_env("StackBlocks-v1", 4, CorrectionConfig(), asynchronous=True)
    obs, info = envs.reset(seed=[0, 1, 2, 3])
    obs, reward, terminated, truncated, info = envs.step(actions)   # actions: (4, 8) numpy
    info.get("graspcorrect")   # object array: per env, its list of records this step (or None)

Sub-env outputs are numpy and unbatched (as ManiSkill's ``CPUGymWrapper``), except that the hook's
records stay a list of JSON-ready dicts. Synchronous vector envs keep every sim in this process,
so a policy can read its env's simulator (``envs.envs[i].hook``); asynchronous ones run a process
per env, for policies that only read observations.
"""

from __future__ import annotations

from functools import partial

import gymnasium as gym
import torch
from mani_skill.utils import common

from .config import CorrectionConfig
from .hook import GraspCorrect


class HookedCPUEnv(gym.Wrapper):
    """One hooked CPU env as a standard (unbatched, numpy) gymnasium env."""

    def __init__(self, env: GraspCorrect):
        super().__init__(env)
        u = env.unwrapped
        if u.num_envs != 1:
            raise ValueError(f"HookedCPUEnv holds one CPU env; this one has num_envs={u.num_envs}")
        self.observation_space = u.single_observation_space
        self.action_space = u.single_action_space

    @property
    def hook(self) -> GraspCorrect:
        return self.env

    @staticmethod
    def _info(info: dict) -> dict:
        records = info.pop("graspcorrect", None)
        out = common.unbatch(common.to_numpy(info))
        if records is not None:
            out["graspcorrect"] = records
        return out

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        return common.unbatch(common.to_numpy(obs)), self._info(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(torch.as_tensor(action, dtype=torch.float32)[None])
        return (common.unbatch(common.to_numpy(obs)), float(reward[0]), bool(terminated[0]), bool(truncated[0]),
                self._info(info))

    def render(self):
        return common.unbatch(common.to_numpy(self.env.render()))


CPUSlot = HookedCPUEnv  # the name before 2026-12-18


def _hooked_env(task: str, config: CorrectionConfig | None, make_kwargs: dict) -> HookedCPUEnv:
    from ms_graspcorrect.envs import make_env

    return HookedCPUEnv(GraspCorrect(make_env(task, **make_kwargs), config))


def make_vector_env(task: str, num_envs: int, config: CorrectionConfig | None = None, asynchronous: bool = False,
                    **make_kwargs) -> gym.vector.VectorEnv:
    """``num_envs`` hooked CPU sims of ``task`` as one gymnasium vector env (``make_kwargs`` go to
    :func:`~ms_graspcorrect.envs.make_env`)."""
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1; got {num_envs}")
    fns = [partial(_hooked_env, task, config, make_kwargs) for _ in range(num_envs)]
    return gym.vector.AsyncVectorEnv(fns, context="spawn") if asynchronous else gym.vector.SyncVectorEnv(fns)
