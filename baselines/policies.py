"""Policies under test, behind one interface: ``reset(seed)`` after ``env.reset`` and ``act(obs)``
(and optionally a ``done`` property: the episode may end early once it is true).

``load_policy(spec, env, task)`` understands:

- ``expert``: the scripted expert with the default grasp noise (:class:`GraspNoise`);
- ``expert-clean``: the same without noise;
- ``solution-low`` / ``solution-high`` / ``solution-clean``: the stock-task policies written
  independently of this package from ManiSkill's motion-planning solutions
  (:mod:`.solution_policies`), with Gaussian grasp noise at two levels, or none;
- ``keyframe`` / ``keyframe:<path>``: the learned keyframe policy (:mod:`.keyframe_policy`); plain
  ``keyframe`` reads ``<policy_dir>/<task>/keyframe.pt``, a folder path ``<path>/<task>/keyframe.pt``;
- ``bc`` / ``bc:<path>``: the behaviour-cloned MLP (:mod:`.bc_policy`); plain ``bc`` reads
  ``<policy_dir>/<task>/bc.pt``;
- ``dp:<path>``: the Diffusion Policy (:mod:`.diffusion_policy`): a ``dp.pt`` file, or a folder
  holding ``<path>/<task>/dp.pt``;
- ``<file>.pt`` / ``torchscript:<file>``: a TorchScript module mapping the flat observation tensor
  (B, obs_dim) to the action (B, act_dim);
- ``<module>:<factory>``: ``factory(env)`` from an importable module, returning an object with
  ``act(obs)`` (and optionally ``reset(seed)``) or a plain callable ``obs -> action``.

For a policy trained with ManiSkill's own baselines (e.g. ``examples/baselines/ppo``), write a
factory that rebuilds its ``Agent``, loads the checkpoint and returns
``lambda obs: agent.get_action(obs, deterministic=True)``; see docs/results.md.
"""

from __future__ import annotations

import importlib
import warnings
from pathlib import Path

import torch

from .grasp_noise import GraspNoise
from .scripted_expert import ScriptedExpert


class ExpertPolicy:
    def __init__(self, env, noise: GraspNoise | None = None, noise_seed: int = 0):
        self.expert = ScriptedExpert(env, noise=noise, noise_seed=noise_seed)

    def reset(self, seed: int) -> None:
        self.expert.reset(seed)

    def act(self, obs=None) -> torch.Tensor:
        return self.expert.act()

    @property
    def done(self) -> bool:
        """The last grasp's plan has run out and the arm has held its last target for a few steps."""
        return self.expert.finished and self.expert._t >= self.expert.horizon + 5


class CallablePolicy:
    """Adapts a callable ``obs -> action`` (and an optional ``reset``) to the interface."""

    def __init__(self, fn, name: str):
        self.fn, self.name = fn, name

    def reset(self, seed: int) -> None:
        reset = getattr(self.fn, "reset", None)
        if callable(reset):
            reset(seed)

    @torch.no_grad()
    def act(self, obs) -> torch.Tensor:
        act = getattr(self.fn, "act", None)
        return act(obs) if callable(act) else self.fn(obs)


SCRIPTED = ("expert", "expert-clean", "solution-low", "solution-high", "solution-clean")


def policy_file(spec: str, task: str, policy_dir: str | Path = "results/policies") -> Path | None:
    """The file a policy spec loads for ``task`` (keyframe, BC, TorchScript), or ``None``."""
    if spec == "keyframe" or spec.startswith("keyframe:"):
        path = Path(policy_dir) if spec == "keyframe" else Path(spec.removeprefix("keyframe:"))
        return path / task / "keyframe.pt" if spec == "keyframe" or path.is_dir() else path
    if spec == "bc" or spec.startswith("bc:"):
        return Path(policy_dir) / task / "bc.pt" if spec == "bc" else Path(spec[3:])
    if spec.startswith("dp:"):
        path = Path(spec[3:])
        return path / task / "dp.pt" if path.is_dir() else path
    if spec.endswith(".pt") or spec.startswith("torchscript:"):
        return Path(spec.removeprefix("torchscript:"))
    return None


def check_policy_spec(spec: str, task: str, policy_dir: str | Path = "results/policies") -> None:
    """Raise now (``ValueError``, ``FileNotFoundError``) for a spec that :func:`load_policy` would
    refuse later: an unknown form, a missing file, a factory that does not import."""
    if spec in SCRIPTED:
        return
    path = policy_file(spec, task, policy_dir)
    if path is not None:
        if path.is_file():
            return
        if spec.startswith("keyframe"):
            raise FileNotFoundError(f"no keyframe policy for {task} at {path}; train one with "
                                    f"`python -m ms_graspcorrect.baselines.keyframe_policy --task {task} --out <folder>`")
        if spec.startswith("bc"):
            raise FileNotFoundError(f"no BC checkpoint for {task} at {path}; train one with "
                                    f"`python -m ms_graspcorrect.baselines.bc_policy --task {task} --out {Path(policy_dir)}`")
        if spec.startswith("dp:"):
            raise FileNotFoundError(f"no diffusion policy checkpoint for {task} at {path}; train one with "
                                    f"`python -m ms_graspcorrect.baselines.diffusion_policy --demos <trajectory.h5> --out <folder>`")
        raise FileNotFoundError(f"TorchScript policy not found: {path}")
    if ":" in spec:
        mod_name, _, attr = spec.partition(":")
        try:
            factory = getattr(importlib.import_module(mod_name), attr)
        except (ImportError, AttributeError) as e:
            raise ValueError(f"cannot load policy factory {spec!r}: {e}") from e
        if not callable(factory):
            raise ValueError(f"policy factory {spec!r} is not callable")
        return
    raise ValueError(f"unknown policy spec {spec!r}: use {', '.join(SCRIPTED)}, keyframe, keyframe:<path>, bc, bc:<path>, dp:<path>, "
                     f"<file>.pt or module:factory")


def load_policy(spec: str, env, task: str, policy_dir: str | Path = "results/policies"):
    """A policy for ``env`` (see the module docstring for the spec forms)."""
    check_policy_spec(spec, task, policy_dir)
    if spec == "expert":
        return ExpertPolicy(env, GraspNoise())
    if spec == "expert-clean":
        return ExpertPolicy(env, GraspNoise.none())
    if spec in SCRIPTED:  # solution-*
        from . import solution_policies

        return getattr(solution_policies, spec.removeprefix("solution-"))(env)
    path = policy_file(spec, task, policy_dir)
    if spec.startswith("keyframe"):
        from .keyframe_policy import KeyframePolicy

        return KeyframePolicy.load(path, env)
    if spec.startswith("bc"):
        from .bc_policy import BCPolicy

        return CallablePolicy(BCPolicy.load(path), spec)
    if spec.startswith("dp:"):
        from .diffusion_policy import DiffusionPolicy

        return DiffusionPolicy.load(path, env)
    if path is not None:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                module = torch.jit.load(str(path), map_location="cpu").eval()
        except Exception as e:
            raise ValueError(f"{path} is not a loadable TorchScript policy: {e}") from e
        return CallablePolicy(module, spec)
    mod_name, _, attr = spec.partition(":")
    policy = getattr(importlib.import_module(mod_name), attr)(env)
    return policy if callable(getattr(policy, "act", None)) and callable(getattr(policy, "reset", None)) \
        else CallablePolicy(policy, spec)
