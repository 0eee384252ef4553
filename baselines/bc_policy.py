"""A learned policy to correct: state-based behaviour cloning of the clean scripted expert.

The point of this policy is that it was not written for GraspCorrect: it maps the env's flat
state observation (and its own step count) to ``pd_joint_pos`` actions with an MLP, trained by regression on the clean
expert's demonstrations, and grasps wherever its imitation puts the hand. Train it with::

    python -m ms_graspcorrect.baselines.bc_policy --task StackBlocks-v1 --demos 60 --out results/policies

The demonstrations are ManiSkill trajectories (:mod:`.demos`: ``<out>/<task>/trajectory.h5`` +
``.json``, resumable), so ``--trajectory <file>.h5`` trains on anyone's ``pd_joint_pos`` state
demonstrations instead; the checkpoint goes to ``<out>/<task>/bc.pt`` (weights, normalisers,
config; written atomically).
"""

from __future__ import annotations

import argparse
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm


@dataclass(frozen=True)
class BCConfig:
    """``space``: ``joint`` predicts pd_joint_pos targets; ``ee`` predicts the TCP target (position
    and a 6D rotation, from the demonstrations' joint targets by forward kinematics) and acts in
    pd_ee_pose."""

    space: str = "joint"
    hidden: int = 256
    layers: int = 3
    steps: int = 4000
    batch: int = 256
    lr: float = 1e-3
    seed: int = 0


class BCNet(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 256, layers: int = 3):
        super().__init__()
        dims = [obs_dim] + [hidden] * layers
        mods = []
        for a, b in zip(dims[:-1], dims[1:]):
            mods += [nn.Linear(a, b), nn.SiLU()]
        self.net = nn.Sequential(*mods, nn.Linear(hidden, act_dim))

    def forward(self, x):
        return self.net(x)


#: The policy also sees its own step count (scaled by this): the expert it imitates is timed.
STEP_SCALE = 100.0


def with_step(obs: torch.Tensor, step) -> torch.Tensor:
    step = torch.as_tensor(step, dtype=torch.float32).reshape(-1, 1).expand(obs.shape[0], 1)
    return torch.cat([obs, step / STEP_SCALE], -1)


def episode_steps(episode: np.ndarray) -> np.ndarray:
    """Index of each row within its (contiguous) episode."""
    starts = np.r_[0, np.nonzero(np.diff(episode))[0] + 1]
    steps = np.arange(len(episode))
    return steps - np.repeat(starts, np.diff(np.r_[starts, len(episode)]))


class BCPolicy:
    """``act(obs) -> (B, 8)`` joint targets and gripper command, from a checkpoint."""

    def __init__(self, net: BCNet, stats: dict[str, torch.Tensor], config: BCConfig, task: str):
        self.net, self.stats, self.config, self.task = net.eval(), stats, config, task
        self.t = 0

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu") -> BCPolicy:
        ck, net = load_checkpoint(path, "BC", lambda ck: BCNet(ck["obs_dim"], ck["act_dim"], ck["config"]["hidden"],
                                                               ck["config"]["layers"]), device=device)
        return cls(net, ck["stats"], BCConfig(**ck["config"]), ck["task"])

    def reset(self, seed: int | None = None) -> None:
        self.t = 0

    @torch.no_grad()
    def act(self, obs) -> torch.Tensor:
        s = self.stats
        obs = torch.as_tensor(obs, dtype=torch.float32).reshape(-1, s["obs_mean"].shape[0] - 1)
        x = (with_step(obs, self.t) - s["obs_mean"]) / s["obs_std"]
        self.t += 1
        a = self.net(x) * s["act_std"] + s["act_mean"]
        grip = torch.where(a[:, -1:] >= 0, torch.ones_like(a[:, -1:]), -torch.ones_like(a[:, -1:]))
        if self.config.space == "ee":
            from mani_skill.utils.geometry.rotation_conversions import matrix_to_euler_angles

            return torch.cat([a[:, :3], matrix_to_euler_angles(rotation_6d_to_matrix(a[:, 3:9]), "XYZ"), grip], -1)
        return torch.cat([a[:, :-1], grip], -1)


def ee_labels(joint_actions: np.ndarray) -> np.ndarray:
    """(N, 8) joint targets + gripper -> (N, 10) TCP position, 6D rotation, gripper (robot base)."""
    from ms_graspcorrect.kinematics import PandaIK

    q = torch.as_tensor(joint_actions[:, :7], dtype=torch.float32)
    p, r = PandaIK().forward(q)
    return torch.cat([p, matrix_to_rotation_6d(r), torch.as_tensor(joint_actions[:, 7:8])], -1).numpy()


def matrix_to_rotation_6d(r: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations -> (..., 6): the first two columns (inverse of :func:`rotation_6d_to_matrix`)."""
    return torch.cat([r[..., :, 0], r[..., :, 1]], -1)


def rotation_6d_to_matrix(six: torch.Tensor) -> torch.Tensor:
    a, b = six[:, :3], six[:, 3:]
    x = a / a.norm(dim=-1, keepdim=True)
    y = b - (x * b).sum(-1, keepdim=True) * x
    y = y / y.norm(dim=-1, keepdim=True)
    return torch.stack([x, y, torch.cross(x, y, dim=-1)], -1)


def demonstrations(data: dict, task: str) -> dict[str, np.ndarray]:
    """The rows BC regresses on, from :func:`~.demos.load_demos`'s trajectories: ``obs`` (N, obs_dim),
    ``act`` (N, 8) and ``episode`` (N,). The trajectories must be ``task``'s, in ``pd_joint_pos``."""
    from ms_graspcorrect.envs import check_single_grasp

    from .demos import check_demos

    check_single_grasp(task)
    check_demos(data, task, "pd_joint_pos", "BC")
    obs = [o[:len(a)] for o, a in zip(data["obs"], data["actions"])]
    return dict(obs=np.concatenate(obs), act=np.concatenate(data["actions"]),
                episode=np.concatenate([np.full(len(a), i) for i, a in enumerate(data["actions"])]))


def save_npz(path: Path, data: dict[str, np.ndarray]) -> None:
    """Write ``data`` to ``path`` under a temporary name first, so an interrupted run leaves the
    previous file whole."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **data)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path, what: str, build, weights: str = "weights",
                    device: str = "cpu") -> tuple[dict, torch.nn.Module]:
    """A checkpoint dict and the network ``build(ck)`` makes with ``ck[weights]`` loaded into it.
    A missing file raises ``FileNotFoundError``, an unreadable one ``ValueError``, each naming the
    file and ``what`` it should be ("BC", "keyframe policy", ...)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} checkpoint not found: {path}")
    try:
        ck = torch.load(path, map_location=device, weights_only=False)
        net = build(ck)
        net.load_state_dict(ck[weights])
    except Exception as e:
        raise ValueError(f"{path} is not a readable {what} checkpoint: {e}") from e
    return ck, net


def save_checkpoint(ck: dict, path: Path) -> None:
    """``torch.save`` under a temporary name, then renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(ck, tmp)
    os.replace(tmp, path)


def train(task: str, data: dict[str, np.ndarray], out: Path, config: BCConfig = BCConfig(),
          progress: bool = True) -> BCPolicy:
    torch.manual_seed(config.seed)
    obs = with_step(torch.as_tensor(data["obs"]), episode_steps(data["episode"]))
    act = torch.as_tensor(ee_labels(data["act"]) if config.space == "ee" else data["act"])
    stats = dict(obs_mean=obs.mean(0), obs_std=obs.std(0).clamp(min=1e-3), act_mean=act.mean(0),
                 act_std=act.std(0).clamp(min=1e-3))
    x, y = (obs - stats["obs_mean"]) / stats["obs_std"], (act - stats["act_mean"]) / stats["act_std"]
    net = BCNet(obs.shape[1], act.shape[1], config.hidden, config.layers)
    fit_regression(net, x, y, config.steps, config.batch, config.lr, config.seed, f"bc {task}", progress)
    ck = dict(weights=net.state_dict(), stats=stats, config=asdict(config), task=task, obs_dim=obs.shape[1],
              act_dim=act.shape[1], demos=int(len(np.unique(data["episode"]))))
    save_checkpoint(ck, out / "bc.pt")
    return BCPolicy(net, stats, config, task)


def fit_regression(net: nn.Module, x: torch.Tensor, y: torch.Tensor, steps: int, batch: int, lr: float, seed: int,
                   desc: str, progress: bool = True, weight_decay: float = 0.0, augment=None) -> nn.Module:
    """Minibatch MSE regression of ``net(x)`` onto ``y`` with Adam(W) and a cosine schedule;
    ``augment(x_batch, generator)``, if given, perturbs each input batch."""
    torch.manual_seed(seed)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    g = torch.Generator().manual_seed(seed)
    bar = tqdm(range(steps), desc=desc, disable=not progress)
    for _ in bar:
        idx = torch.randint(0, len(x), (batch,), generator=g)
        xb = x[idx] if augment is None else augment(x[idx], g)
        loss = nn.functional.mse_loss(net(xb), y[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        bar.set_postfix(loss=f"{loss.item():.4f}")
    return net.eval()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", nargs="+", required=True)
    ap.add_argument("--demos", type=int, default=60, help="clean expert episodes to record (failed ones are dropped)")
    ap.add_argument("--trajectory", type=Path, default=None,
                    help="train on this ManiSkill trajectory (.h5 + .json, pd_joint_pos, state) instead of recording")
    ap.add_argument("--steps", type=int, default=BCConfig.steps)
    ap.add_argument("--space", choices=("joint", "ee"), default="joint")
    ap.add_argument("--out", type=Path, default=Path("results/policies"))
    args = ap.parse_args(argv)
    from .demos import load_demos, record_demos

    for task in args.task:
        path = args.trajectory or record_demos(task, args.demos, args.out)
        train(task, demonstrations(load_demos(path), task), args.out / task, BCConfig(steps=args.steps, space=args.space))


if __name__ == "__main__":
    main()
