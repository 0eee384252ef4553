"""A learned keyframe policy to correct: state -> the next TCP keyframe, reached by a motion planner.

The paper corrects 3D Diffuser Actor, a *keyframe* policy: it predicts the next end-effector pose
and gripper state from the observation, and a motion planner gets the arm there. This is the
state-based, CPU-sized version of that idea, trained here on the clean scripted expert's
demonstrations and not written for GraspCorrect:

- a demonstration is cut into the expert's segments (pre-grasp, descent, close, lift, transport,
  release, ...); each gives one sample: the env's flat state observation when the segment starts
  and the keyframe index -> the segment's TCP target (position and 6D rotation in the robot base
  frame) and gripper command;
- an MLP regresses the keyframe from the observation; the policy predicts one keyframe at a time,
  from the observation at that moment, and reaches it with the same joint-space planner as the
  expert (:func:`~ms_graspcorrect.motion.plan_joint_path`), with the demonstrations' timing;
- it grasps wherever its regression puts the hand: a few millimetres to centimetres off, and
  turned, which is the kind of grasp error the hook is for;
- a task of several grasps (StackBlocks-v2's 2-4 blocks, StackCups-v2's 2 cups, PlaceCups-v2's
  1-3 mugs) repeats the expert's segments once per grasp: keyframe ``g * K + k`` is segment ``k`` of
  grasp ``g``, and an episode runs ``grasps_needed * K`` of them. How many grasps the episode needs
  comes from the env (its variation, as the instruction would tell a language-conditioned policy);
  which object to grasp next, from the observation (the task's current target).

When the env has advanced without it (another controller drove the arm, e.g. the hook executing a
correction), the policy takes its current keyframe as done and predicts the next one from the
current observation. Train with::

    python -m ms_graspcorrect.baselines.keyframe_policy --task StackBlocks-v1 --demos 150 --out results/policies

Demonstrations go to ``<out>/<task>/keyframes.npz`` (resumable: saved every 10 episodes, existing
ones kept), the checkpoint to ``<out>/<task>/keyframe.pt`` (written atomically), and the held-out
keyframe errors to ``<out>/<task>/keyframe_eval.json``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from .bc_policy import (BCNet, fit_regression, load_checkpoint, matrix_to_rotation_6d, rotation_6d_to_matrix, save_checkpoint,
                        save_npz)
from .demos import DEMO_SEED, demo_arguments


@dataclass(frozen=True)
class KeyframeConfig:
    hidden: int = 512
    layers: int = 3
    steps: int = 8000
    batch: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    #: Gaussian noise (in units of each observation feature's std) added to the inputs while
    #: training, so that states a little off the demonstrations' still map to sensible keyframes
    obs_noise: float = 0.0
    holdout: float = 0.1
    seed: int = 0


def _base_frame_labels(expert) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The expert's segments as (K, 9) base-frame TCP position + 6D rotation, (K,) gripper
    commands and (K,) fixed step counts (-1 where the planner sizes the segment by distance)."""
    u = expert.env
    base_inv = u.agent.robot.pose.inv()
    poses, grips, steps = [], [], []
    for pose, n, grip in expert.segments:
        local = (base_inv * pose).to_transformation_matrix()[0].cpu()
        poses.append(torch.cat([local[:3, 3], matrix_to_rotation_6d(local[:3, :3])]).numpy())
        grips.append(float(grip))
        steps.append(-1 if n is None else int(n))
    return np.stack(poses).astype(np.float32), np.array(grips, np.float32), np.array(steps, np.int64)


def collect_keyframes(task: str, n: int, path: Path, noise: float = 0.0, progress: bool = True) -> dict[str, np.ndarray]:
    """``n`` expert episodes (seeds ``DEMO_SEED + i``); the successful ones become
    demonstrations: obs (D, G * K, obs_dim) at each segment start, pose (D, G * K, 9), grip
    (D, G * K), grasps (D,) made, steps (K,) per grasp's segment, seed (D,), with ``G`` the task's
    most grasps and keyframes past a demonstration's last grasp zero-filled. Tried seeds are
    remembered in ``tried`` so a rerun goes on.

    ``noise`` > 0 varies the demonstrated grasps (:meth:`GraspNoise.scaled` of the default noise,
    e.g. 0.4: up to 10 mm and 8 deg) with an expert that plans the rest from the grasp it made
    (``aware``), as varied human demonstrations would be; 0 gives the clean expert's."""
    from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
    from ms_graspcorrect.envs import make_env, task_grasps

    data = dict(np.load(path)) if path.is_file() else {}
    if data and float(data.get("noise", 0.0)) != noise:
        raise ValueError(f"{path} holds demonstrations with grasp noise {float(data['noise'])}, not {noise}; "
                         f"use another --out")
    tried = int(data.get("tried", 0))
    if tried >= n:
        return data
    most = task_grasps(task)
    env = make_env(task)
    expert = ScriptedExpert(env, noise=GraspNoise.scaled(noise) if noise > 0 else None, noise_seed=1, aware=True)
    names = ("obs", "pose", "grip", "grasps", "seed")
    rows = {k: list(data[k]) for k in names} if data else {k: [] for k in names}
    if data and "grasps" not in data:  # written before tasks of several grasps: one each
        rows["grasps"] = [1] * len(rows["seed"])
    steps = data.get("steps")
    for i in tqdm(range(tried, n), desc=f"keyframe demos {task}", disable=not progress):
        seed = DEMO_SEED + i
        obs, _ = env.reset(seed=seed)
        expert.reset(seed)
        labels, seen, info, grasp, t, start, starts = [], [], {}, -1, 0, 0, ()
        while not expert.finished:
            action = expert.act()  # plans the next grasp, from the scene in ``obs``, when one ends
            if expert.grasp_index != grasp:
                grasp, start = expert.grasp_index, t
                starts = {0, *expert.segment_ends[:-1]}
                labels.append(_base_frame_labels(expert))
            if t - start in starts:
                seen.append(obs[0].cpu().numpy())
            obs, _, _, _, info = env.step(action)
            t += 1
        if bool(info["success"][0]) and not expert.ik_failed_any.any():
            for _, _, seg_steps in labels:
                if steps is not None and (len(seg_steps) != len(steps) or (seg_steps != steps).any()):
                    raise RuntimeError(f"{task}: the expert's segments changed between grasps or demonstrations")
                steps = seg_steps
            pad = lambda a: np.concatenate([a, np.zeros((len(steps) * most - len(a),) + a.shape[1:], a.dtype)])  # noqa: E731
            rows["obs"].append(pad(np.stack(seen).astype(np.float32)))
            rows["pose"].append(pad(np.concatenate([p for p, _, _ in labels])))
            rows["grip"].append(pad(np.concatenate([g for _, g, _ in labels])))
            rows["grasps"].append(len(labels))
            rows["seed"].append(seed)
        if (i + 1) % 10 == 0 or i + 1 == n:
            if rows["seed"]:
                save_npz(path, dict(**{k: np.stack(v) for k, v in rows.items()}, steps=steps, tried=np.array(i + 1),
                                 noise=np.array(noise)))
    env.close()
    if not rows["seed"]:
        raise RuntimeError(f"{task}: none of {n} expert episodes succeeded; no demonstrations")
    return dict(np.load(path))


def _made_keyframes(data: dict[str, np.ndarray]) -> np.ndarray:
    """(D, G * K) bool: the keyframes each demonstration made (the rest are padding)."""
    d, kt = data["grip"].shape
    grasps = data.get("grasps", np.ones(d, np.int64))
    return np.arange(kt)[None] < (grasps * len(data["steps"]))[:, None]


def _inputs(obs: torch.Tensor, k: int | torch.Tensor, num_keyframes: int) -> torch.Tensor:
    k = torch.as_tensor(k).reshape(-1).expand(obs.shape[0])
    return torch.cat([obs, torch.nn.functional.one_hot(k.long(), num_keyframes).float()], -1)


class KeyframePolicy:
    """``reset(seed)`` after ``env.reset``, then ``act(obs) -> (B, 8)`` pd_joint_pos targets and
    gripper command. All envs of a batch share the keyframe clock (and make the most grasps any
    of them needs)."""

    def __init__(self, net: BCNet, ck: dict, env=None):
        self.net, self.ck = net.eval(), ck
        self.stats = ck["stats"]
        #: fixed step counts (None: sized by distance) of one grasp's segments
        self.steps = [None if s < 0 else int(s) for s in ck["steps"]]
        self.max_grasps = int(ck.get("max_grasps", 1))
        self.grip_values = torch.as_tensor(ck["grip_values"])
        self.env = env
        self.ik = None
        self.reset()

    @classmethod
    def load(cls, path: str | Path, env=None) -> KeyframePolicy:
        ck, net = load_checkpoint(path, "keyframe policy",
                                  lambda ck: BCNet(ck["in_dim"], 10, ck["config"]["hidden"], ck["config"]["layers"]))
        return cls(net, ck, env)

    @property
    def keyframes_per_grasp(self) -> int:
        return len(self.steps)

    @property
    def num_keyframes(self) -> int:
        """Keyframes of the present episode: one grasp's for each grasp the task needs when the
        episode starts (counted once: a task's ``grasps_needed`` counts the grasps *still*
        needed, and falls as objects are placed)."""
        if self._episode_keyframes is not None:
            return self._episode_keyframes
        needed = getattr(self.env.unwrapped, "grasps_needed", None) if self.env is not None else None
        grasps = self.max_grasps if needed is None else int(torch.as_tensor(needed).max())
        return self.keyframes_per_grasp * min(max(grasps, 1), self.max_grasps)

    def reset(self, seed: int | None = None) -> None:
        self.k, self._plan, self._pos, self._last_step, self._held = -1, None, 0, None, 0
        self._episode_keyframes = None

    @torch.no_grad()
    def predict(self, obs, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Keyframe ``k`` from ``obs``: (B, 4, 4) TCP pose in the robot base frame, (B,) gripper."""
        s = self.stats
        if isinstance(obs, dict):
            raise ValueError("KeyframePolicy reads the flat state observation: make the env with obs_mode='state'")
        obs = torch.as_tensor(obs, dtype=torch.float32)
        if obs.shape[-1] != s["obs_mean"].shape[0]:
            raise ValueError(f"observation has {obs.shape[-1]} features; this policy was trained on "
                             f"{s['obs_mean'].shape[0]} (another task or obs mode?)")
        obs = obs.reshape(-1, s["obs_mean"].shape[0])
        x = _inputs((obs - s["obs_mean"]) / s["obs_std"], k, self.keyframes_per_grasp * self.max_grasps)
        y = self.net(x) * s["y_std"] + s["y_mean"]
        m = torch.eye(4).repeat(len(y), 1, 1)
        m[:, :3, :3] = rotation_6d_to_matrix(y[:, 3:9])
        m[:, :3, 3] = y[:, :3]
        grip = self.grip_values[(y[:, 9:10] - self.grip_values[None]).abs().argmin(-1)]
        return m, grip

    def _next_keyframe(self, obs) -> None:
        from mani_skill.utils.structs.pose import Pose

        from ms_graspcorrect.kinematics import PandaIK, matrix_to_quat
        from ms_graspcorrect.motion import plan_joint_path

        u = self.env.unwrapped
        self.ik = self.ik or PandaIK(device=u.device)
        if self.k < 0:
            self._episode_keyframes = self.num_keyframes  # the episode's count, before anything is placed
        self.k += 1
        m, grip = self.predict(obs, self.k)
        local = Pose.create_from_pq(p=m[:, :3, 3], q=matrix_to_quat(m[:, :3, :3]).float())
        target = u.agent.robot.pose * local.to(u.device)
        path = plan_joint_path(u.agent, self.ik, [(target, self.steps[self.k % self.keyframes_per_grasp],
                                                         grip[:, None].to(u.device))])
        self._plan, self._pos = path.targets.to(u.device), 0

    @torch.no_grad()
    def act(self, obs) -> torch.Tensor:
        if self.env is None:
            raise RuntimeError("KeyframePolicy needs the env it drives: KeyframePolicy.load(path, env)")
        step = int(self.env.unwrapped.elapsed_steps.max())
        if self._last_step is not None and step != self._last_step + 1 and self._plan is not None:
            self._pos = len(self._plan)  # someone else drove the arm: this keyframe is done
        self._last_step = step
        if (self._plan is None or self._pos >= len(self._plan)) and self.k + 1 < self.num_keyframes:
            self._next_keyframe(obs)
        if self._pos >= len(self._plan):
            self._held += 1
            return self._plan[-1]
        self._pos += 1
        return self._plan[self._pos - 1]

    @property
    def done(self) -> bool:
        """The last keyframe is reached and held for a few steps."""
        return self._held >= 5


def train(task: str, data: dict[str, np.ndarray], out: Path, config: KeyframeConfig = KeyframeConfig(),
          progress: bool = True) -> dict:
    """Fit the keyframe MLP on all but a held-out ``config.holdout`` of the demonstrations (the
    keyframes each made); write the checkpoint and the held-out errors per keyframe. Returns those
    errors."""
    d, k_n, obs_dim = data["obs"].shape
    made = torch.as_tensor(_made_keyframes(data))
    rng = np.random.default_rng(config.seed)
    order = rng.permutation(d)
    n_test = int(round(config.holdout * d)) if d >= 4 else 0
    test, fit = order[:n_test], order[n_test:]
    obs = torch.as_tensor(data["obs"])
    y = torch.cat([torch.as_tensor(data["pose"]), torch.as_tensor(data["grip"])[..., None]], -1)
    o_fit, y_fit = obs[fit][made[fit]], y[fit][made[fit]]
    stats = dict(obs_mean=o_fit.mean(0), obs_std=o_fit.std(0).clamp(min=1e-3), y_mean=y_fit.mean(0),
                 y_std=y_fit.std(0).clamp(min=1e-3))
    ks = torch.arange(k_n).repeat(len(fit), 1)[made[fit]]
    x = _inputs((o_fit - stats["obs_mean"]) / stats["obs_std"], ks, k_n)
    torch.manual_seed(config.seed)
    net = BCNet(x.shape[1], 10, config.hidden, config.layers)
    def augment(xb: torch.Tensor, g: torch.Generator) -> torch.Tensor:
        noise = torch.randn(xb.shape[0], obs_dim, generator=g) * config.obs_noise
        return torch.cat([xb[:, :obs_dim] + noise, xb[:, obs_dim:]], -1)

    fit_regression(net, x, (y_fit - stats["y_mean"]) / stats["y_std"], config.steps, config.batch, config.lr,
                   config.seed, f"keyframe {task}", progress, weight_decay=config.weight_decay,
                   augment=augment if config.obs_noise > 0 else None)
    ck = dict(weights=net.state_dict(), stats=stats, config=asdict(config), task=task, in_dim=x.shape[1],
              steps=data["steps"].tolist(), max_grasps=k_n // len(data["steps"]),
              grip_values=np.unique(data["grip"][made.numpy()]).tolist(),
              demos=int(len(fit)), held_out_seeds=data["seed"][test].tolist())
    save_checkpoint(ck, out / "keyframe.pt")
    report = dict(task=task, demos=int(len(fit)), held_out=int(n_test), per_keyframe=[])
    if n_test:
        from ms_graspcorrect.kinematics import matrix_to_quat
        from ms_graspcorrect.motion import quat_angle

        policy = KeyframePolicy(net, ck)
        for k in range(k_n):
            rows = test[made[test, k].numpy()]
            if not len(rows):
                continue  # no held-out demonstration made this many grasps
            m, _ = policy.predict(obs[rows, k], k)
            true = y[rows, k]
            pos = (m[:, :3, 3] - true[:, :3]).norm(dim=-1) * 1000
            rot = torch.rad2deg(quat_angle(matrix_to_quat(m[:, :3, :3]), matrix_to_quat(rotation_6d_to_matrix(true[:, 3:9]))))
            report["per_keyframe"].append(dict(keyframe=k, held_out=int(len(rows)), pos_mm_median=round(float(pos.median()), 2),
                                               pos_mm_max=round(float(pos.max()), 2),
                                               rot_deg_median=round(float(rot.median()), 2),
                                               rot_deg_max=round(float(rot.max()), 2)))
    (out / "keyframe_eval.json").write_text(json.dumps(report, indent=1))
    return report


def main(argv=None) -> None:
    ap = demo_arguments(__doc__, 150)
    ap.add_argument("--train-demos", type=int, default=None,
                    help="train on the demonstrations of the first N tried seeds only (default: all)")
    ap.add_argument("--demo-dir", type=Path, default=None,
                    help="read <demo-dir>/<task>/keyframes.npz (default: <out>/<task>/keyframes.npz)")
    ap.add_argument("--steps", type=int, default=KeyframeConfig.steps)
    ap.add_argument("--obs-noise", type=float, default=KeyframeConfig.obs_noise,
                    help="input noise while training, in units of each feature's std (0: none)")
    ap.add_argument("--out", type=Path, default=Path("results/policies"))
    args = ap.parse_args(argv)
    for task in args.task:
        data = collect_keyframes(task, args.demos, (args.demo_dir or args.out) / task / "keyframes.npz", args.demo_noise)
        if args.train_demos is not None:
            keep = data["seed"] < DEMO_SEED + args.train_demos
            data = {k: v[keep] if k in ("obs", "pose", "grip", "grasps", "seed") else v for k, v in data.items()}
        report = train(task, data, args.out / task, KeyframeConfig(steps=args.steps, obs_noise=args.obs_noise))
        for row in report["per_keyframe"]:
            print(task, row)


if __name__ == "__main__":
    main()
