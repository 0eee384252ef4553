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

The demonstrations are ManiSkill trajectories (:mod:`.demos`: ``<out>/<task>/trajectory.h5`` +
``.json``, resumable by chunks), which store the expert's segment ends with each episode;
``--trajectory <file>.h5`` trains on anyone's ``pd_joint_pos`` state demonstrations, cut where
their gripper changes and their motion stops or dips (:func:`segment_ends`). The checkpoint goes
to ``<out>/<task>/keyframe.pt`` (written atomically), the held-out keyframe errors to
``<out>/<task>/keyframe_eval.json``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from .bc_policy import BCNet, fit_regression, load_checkpoint, matrix_to_rotation_6d, rotation_6d_to_matrix, save_checkpoint
from .demos import DEMO_SEED, demo_arguments, record_demos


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


def segment_ends(actions: np.ndarray, still: float = 1e-4, dip: float = 0.4) -> list[int]:
    """Where a demonstration's segments end, from its ``pd_joint_pos`` actions alone (for
    trajectories that do not store them), as keyframe policies cut RLBench demonstrations (3D
    Diffuser Actor, PerAct): the gripper command changes, the arm's commanded motion stops or
    starts (no joint target moves by ``still`` rad), or its speed dips below ``dip`` of its
    neighbourhood's peak between two moves (a planner's segments ease out and in); and the last
    step. On this package's expert's demonstrations (15 StackCube-v1, 15 PickCube-v1, 8
    StackBlocks-v2) it finds every segment end, the dips within one step, for ``dip`` from 0.3 to
    0.5; at 0.2 it misses the end of short moves (a third of StackCube-v1's)."""
    a = np.asarray(actions, np.float64)
    dq = np.r_[np.inf, np.abs(np.diff(a[:, :7], axis=0)).max(1)]  # dq[t]: how far action t moved
    moving = dq >= still
    ends = set((np.nonzero(np.diff(a[:, 7]) != 0)[0] + 1).tolist())
    ends |= set((np.nonzero(np.diff(moving.astype(int)) != 0)[0] + 1).tolist())
    v = np.r_[np.inf, dq[1:-1] + dq[2:], np.inf]  # v[t]: the speed through action t
    for t in range(2, len(a) - 1):
        if moving[t] and moving[t + 1] and v[t] <= v[t - 1] and v[t] < v[t + 1] \
                and v[t] < dip * v[max(1, t - 10):min(t + 10, len(a) - 1)].max():
            ends.add(t + 1)
    ends.add(len(a))
    out: list[int] = []
    for e in sorted(ends):
        if not out or e - out[-1] > 2:  # one boundary seen twice (a stop next to a dip)
            out.append(int(e))
    return out


def trajectory_keyframes(path: str | Path, task: str | None = None) -> dict[str, np.ndarray]:
    """A keyframe policy's demonstrations from a ManiSkill trajectory (``pd_joint_pos``, flat state
    obs; :func:`~.demos.record_demos` writes them): per trajectory, obs (G * K, obs_dim) at each
    segment's start, pose (G * K, 9) the segment's TCP target in the robot base frame (forward
    kinematics of its last joint target: position and 6D rotation), grip (G * K) its gripper
    command; grasps made, steps (K,) per grasp's segment (-1: sized by distance), seed. ``G`` is
    the most grasps of any trajectory; keyframes past a trajectory's last grasp are zero-filled.

    The segments come from the trajectory's ``segment_ends`` / ``segment_steps`` / ``grasps``
    episode keys where it has them (this package's demonstrations), else from :func:`segment_ends`
    with one grasp per closing of the gripper and a segment's step count fixed where every
    trajectory gives it the same. ``task``, if given, must be the trajectories' env id."""
    from ms_graspcorrect.kinematics import PandaIK

    from .demos import check_demos, load_demos

    path = Path(path)
    data = load_demos(path)
    check_demos(data, task, "pd_joint_pos", f"the keyframe policy ({path})")
    episodes = data["episodes"]
    cuts, grasps, fixed = [], [], None
    for ep, act in zip(episodes, data["actions"]):
        if "segment_ends" in ep:
            cuts.append([int(e) for e in ep["segment_ends"]])
            grasps.append(int(ep["grasps"]))
            if fixed is not None and fixed != ep["segment_steps"]:
                raise ValueError(f"{path}: the segments differ between trajectories (episode {ep['episode_id']})")
            fixed = list(ep["segment_steps"])
        else:
            cuts.append(segment_ends(act))
            grasps.append(max(1, int((np.diff(act[:, 7]) < 0).sum())))
    per = {len(c) / g for c, g in zip(cuts, grasps)}
    if len(per) != 1 or not float(next(iter(per))).is_integer():
        raise ValueError(f"{path}: the trajectories do not share one segment structure per grasp (segments per grasp: "
                         f"{sorted(per)}); a keyframe policy needs one")
    k = int(next(iter(per)))
    if fixed is None:  # a segment's length is fixed where every trajectory and grasp agrees on it
        lengths = np.concatenate([np.diff([0] + c).reshape(-1, k) for c in cuts])
        fixed = [int(col[0]) if (col == col[0]).all() else -1 for col in lengths.T]
    most, ik = max(grasps), PandaIK()
    rows = {name: [] for name in ("obs", "pose", "grip")}
    for obs, act, c in zip(data["obs"], data["actions"], cuts):
        q = torch.as_tensor(act[np.array(c) - 1, :7], dtype=torch.float32)
        p, r = ik.forward(q)
        pad = lambda x: np.concatenate([x, np.zeros((most * k - len(x),) + x.shape[1:], np.float32)])  # noqa: E731
        rows["obs"].append(pad(obs[[0] + c[:-1]]))
        rows["pose"].append(pad(torch.cat([p, matrix_to_rotation_6d(r)], -1).numpy().astype(np.float32)))
        rows["grip"].append(pad(act[np.array(c) - 1, 7].astype(np.float32)))
    seeds = [ep.get("reset_kwargs", {}).get("seed", ep.get("episode_seed", ep["episode_id"])) for ep in episodes]
    return dict(**{name: np.stack(v) for name, v in rows.items()}, grasps=np.array(grasps, np.int64),
                steps=np.array(fixed, np.int64), seed=np.array([s[0] if isinstance(s, list) else s for s in seeds], np.int64))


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
                    help="record to / read <demo-dir>/<task>/trajectory.h5 (default: <out>/<task>/trajectory.h5)")
    ap.add_argument("--trajectory", type=Path, default=None,
                    help="train on this ManiSkill trajectory (.h5 + .json, pd_joint_pos, state) instead of recording")
    ap.add_argument("--steps", type=int, default=KeyframeConfig.steps)
    ap.add_argument("--obs-noise", type=float, default=KeyframeConfig.obs_noise,
                    help="input noise while training, in units of each feature's std (0: none)")
    ap.add_argument("--out", type=Path, default=Path("results/policies"))
    args = ap.parse_args(argv)
    for task in args.task:
        path = args.trajectory or record_demos(task, args.demos, args.demo_dir or args.out, args.demo_noise)
        data = trajectory_keyframes(path, task)
        if args.train_demos is not None:
            keep = data["seed"] < DEMO_SEED + args.train_demos
            data = {k: v[keep] if k in ("obs", "pose", "grip", "grasps", "seed") else v for k, v in data.items()}
        report = train(task, data, args.out / task, KeyframeConfig(steps=args.steps, obs_noise=args.obs_noise))
        for row in report["per_keyframe"]:
            print(task, row)


if __name__ == "__main__":
    main()
