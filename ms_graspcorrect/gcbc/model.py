"""The GCBC policy: a ResNet with GroupNorm over the stacked current and goal images, a Swish MLP
that predicts the DDPM noise of the corrected pose, and the noise schedule and samplers (diffusers').

The diffused variable is 7-d (position + quaternion) in the :class:`ActionNormalizer`'s
standardised units; the model is conditioned on the image features, the standardised current
action and the diffusion step. :meth:`GCBCModel.correct` turns current/goal images and the
current action into the corrected absolute pose a^o.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from . import geometry
from .config import DiffusionConfig, ModelConfig, TrainConfig


# ------------------------------------------------------------------------------ normaliser
class ActionNormalizer(nn.Module):
    """The one place actions are normalised. Fitted on the training set, saved in the checkpoint.

    * the condition (current action pose, 7-d) is standardised per dimension;
    * the target x (7-d) is ``relative(a, a*)`` or ``a*`` (``mode``) standardised per dimension;
    * ``error_scale`` is the per-dimension std of ``a* - a`` (quaternions sign-aligned), the unit
      of the squared-distance metric (``docs/gcbc.md``).

    Standard deviations are floored at ``min_std`` (m for positions, unitless for quaternions).
    """

    def __init__(self, mode: str = "relative", min_std: float = 1e-3):
        super().__init__()
        if mode not in ("relative", "absolute"):
            raise ValueError(f"ActionNormalizer mode must be 'relative' or 'absolute'; got {mode!r}")
        self.mode = mode
        self.min_std = min_std
        for name in ("cond_mean", "cond_std", "x_mean", "x_std", "error_scale"):
            self.register_buffer(name, torch.zeros(7) if "mean" in name else torch.ones(7))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    def target(self, current: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        if self.mode == "relative":
            return geometry.relative(current, goal)
        q = geometry.quat_align(geometry.quat_normalize(goal[..., 3:7]), current[..., 3:7])
        return torch.cat([goal[..., :3], q], -1)

    def fit(self, current: torch.Tensor, goal: torch.Tensor) -> ActionNormalizer:
        current, goal = current[:, :7].double(), goal[:, :7].double()
        x = self.target(current, goal)
        std = lambda v: v.std(0, unbiased=False).clamp(min=self.min_std)  # noqa: E731
        self.cond_mean.copy_(current.mean(0)), self.cond_std.copy_(std(current))
        self.x_mean.copy_(x.mean(0)), self.x_std.copy_(std(x))
        aligned = torch.cat([goal[:, :3], geometry.quat_align(goal[:, 3:7], current[:, 3:7])], -1)
        self.error_scale.copy_(std(current - aligned))
        self.fitted.fill_(True)
        return self

    def _check(self):
        if not bool(self.fitted):
            raise RuntimeError("ActionNormalizer is not fitted; call fit() or load a checkpoint")

    def encode_cond(self, current: torch.Tensor) -> torch.Tensor:
        self._check()
        return (current[..., :7] - self.cond_mean) / self.cond_std

    def encode(self, current: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        self._check()
        return (self.target(current[..., :7], goal[..., :7]) - self.x_mean) / self.x_std

    def decode(self, current: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Absolute (..., 7) pose from standardised x; the quaternion is normalised (w >= 0)."""
        self._check()
        y = x * self.x_std + self.x_mean
        if self.mode == "relative":
            return geometry.compose(current[..., :7], y)
        return torch.cat([y[..., :3], geometry.quat_canonical(geometry.quat_normalize(y[..., 3:7]))], -1)

    def get_extra_state(self):
        return {"mode": self.mode, "min_std": self.min_std}

    def set_extra_state(self, state):
        self.mode, self.min_std = state["mode"], state["min_std"]


# ------------------------------------------------------------------------------ encoder
def group_norm(c: int) -> nn.GroupNorm:
    # Diffusion Policy's GroupNorm replacement for BatchNorm: 16 channels a group.
    return nn.GroupNorm(max(1, c // 16), c)


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.n1 = group_norm(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.n2 = group_norm(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), group_norm(cout))

    def forward(self, x):
        y = F.relu(self.n1(self.conv1(x)))
        y = self.n2(self.conv2(y))
        return F.relu(y + (x if self.down is None else self.down(x)))


class SpatialSoftmax(nn.Module):
    """Per channel, the softmax-weighted mean image coordinate (x, y) in [-1, 1]: (B, 2C)."""

    def forward(self, x):
        b, c, h, w = x.shape
        att = x.flatten(2).softmax(-1).view(b, c, h, w)
        ys = torch.linspace(-1, 1, h, dtype=x.dtype, device=x.device)
        xs = torch.linspace(-1, 1, w, dtype=x.dtype, device=x.device)
        return torch.cat([(att.sum(2) * xs).sum(-1), (att.sum(3) * ys).sum(-1)], -1)


class ResNetGN(nn.Module):
    """A ResNet of BasicBlocks with GroupNorm; ``blocks=(3,4,6,3)``, ``widths=(64,...,512)`` is
    ResNet-34. Output: (B, out_dim) features."""

    def __init__(self, in_channels: int, widths=(64, 128, 256, 512), blocks=(3, 4, 6, 3), stem: str = "imagenet",
                 pool: str = "spatial_softmax"):
        super().__init__()
        if len(widths) != len(blocks):
            raise ValueError(f"widths {widths} and blocks {blocks} must have the same length")
        if stem == "imagenet":
            self.stem = nn.Sequential(nn.Conv2d(in_channels, widths[0], 7, 2, 3, bias=False), group_norm(widths[0]),
                                      nn.ReLU(), nn.MaxPool2d(3, 2, 1))
        elif stem == "small":
            self.stem = nn.Sequential(nn.Conv2d(in_channels, widths[0], 3, 2, 1, bias=False), group_norm(widths[0]),
                                      nn.ReLU())
        else:
            raise ValueError(f"stem must be 'imagenet' or 'small'; got {stem!r}")
        layers, cin = [], widths[0]
        for i, (c, n) in enumerate(zip(widths, blocks)):
            for j in range(n):
                layers.append(BasicBlock(cin, c, 2 if (j == 0 and i > 0) else 1))
                cin = c
        self.layers = nn.Sequential(*layers)
        if pool == "spatial_softmax":
            self.pool, self.out_dim = SpatialSoftmax(), 2 * cin
        elif pool == "avg":
            self.pool, self.out_dim = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten()), cin
        else:
            raise ValueError(f"pool must be 'spatial_softmax' or 'avg'; got {pool!r}")

    def forward(self, x):
        return self.pool(self.layers(self.stem(x)))


# ------------------------------------------------------------------------------ diffusion
class NoiseSchedule:
    """The forward process and the samplers, on diffusers' schedulers (as ManiSkill's and LeRobot's
    diffusion baselines): ``DDPMScheduler`` for training and the full ancestral chain,
    ``DDIMScheduler`` on the same betas (eta = 0, "trailing" spacing, so its first step is the
    last training step) for the cheap sampler and for ``deterministic`` sampling. Epsilon
    prediction; the predicted clean sample is clipped to ``clip_sample`` standardised units.

    Holds no weights (checkpoints carry none of it): it is rebuilt from the config.
    """

    def __init__(self, config: DiffusionConfig):
        from diffusers import DDIMScheduler, DDPMScheduler

        if config.schedule not in ("squaredcos_cap_v2", "linear"):
            raise ValueError(f"schedule must be 'squaredcos_cap_v2' or 'linear'; got {config.schedule!r}")
        if config.inference not in ("ddpm", "ddim"):
            raise ValueError(f"inference must be 'ddpm' or 'ddim'; got {config.inference!r}")
        t = config.train_steps
        kw = dict(num_train_timesteps=t, beta_schedule=config.schedule, prediction_type="epsilon",
                  clip_sample=config.clip_sample > 0, clip_sample_range=max(config.clip_sample, 1e-6),
                  beta_start=1e-4 * 1000 / t, beta_end=0.02 * 1000 / t)  # linear: DDPM's, scaled to t steps
        self.config = config
        self.ddpm = DDPMScheduler(**kw, variance_type="fixed_small")
        self.ddim = DDIMScheduler(**kw, set_alpha_to_one=True, timestep_spacing="trailing")

    def add_noise(self, x0, eps, s):
        return self.ddpm.add_noise(x0, eps, s)

    @torch.no_grad()
    def sample(self, eps_fn, x, generator=None, deterministic: bool = False):
        """Run the reverse chain from ``x`` (x_T). ``eps_fn(x, s_tensor) -> eps``.

        ``inference = "ddpm"``: the ``train_steps``-step ancestral chain; ``"ddim"``: DDIM in
        ``inference_steps``. ``deterministic``: DDIM (no noise added) in the configured number of
        steps (``train_steps`` for "ddpm").
        """
        cfg = self.config
        ddim = deterministic or cfg.inference == "ddim"
        sched = self.ddim if ddim else self.ddpm
        sched.set_timesteps(cfg.inference_steps if cfg.inference == "ddim" else cfg.train_steps)
        for s in sched.timesteps.tolist():
            eps = eps_fn(x, torch.full((x.shape[0],), s, dtype=torch.long, device=x.device))
            x = sched.step(eps, s, x, generator=generator).prev_sample
        return x


def timestep_embedding(s: torch.Tensor, dim: int) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=s.device) / half)
    args = s.float()[:, None] * freqs[None]
    return torch.cat([args.sin(), args.cos()], -1)


# ------------------------------------------------------------------------------ policy
class GCBCModel(nn.Module):
    """eps_phi(a, o, o*, s): predicts the noise of the standardised corrected pose."""

    def __init__(self, config: TrainConfig):
        super().__init__()
        self.config = config
        m: ModelConfig = config.model
        self.encoder = ResNetGN(6, m.widths, m.blocks, m.stem, m.pool)
        self.normalizer = ActionNormalizer(m.action)
        self.schedule = NoiseSchedule(config.diffusion)
        dims = [self.encoder.out_dim + 7 + 7 + m.time_embed] + [m.mlp_hidden] * m.mlp_layers
        layers = []
        for a, b in zip(dims[:-1], dims[1:]):
            layers += [nn.Linear(a, b), nn.SiLU()]
        self.mlp = nn.Sequential(*layers, nn.Linear(dims[-1], 7))

    # images: (B, 3, H, W) float in [0, 1] at model.image_size
    def encode(self, current_img: torch.Tensor, goal_img: torch.Tensor) -> torch.Tensor:
        x = torch.cat([current_img, goal_img], 1)
        return self.encoder((x - 0.5) / 0.25)

    def eps(self, feat, cond, x, s):
        return self.mlp(torch.cat([feat, cond, x, timestep_embedding(s, self.config.model.time_embed)], -1))

    def loss(self, current_img, goal_img, current_action, goal_action, generator=None) -> tuple[torch.Tensor, dict]:
        """The paper's lambda * |eps_p - eps_p^|^2 + |eps_r - eps_r^|^2, averaged over the batch."""
        x0 = self.normalizer.encode(current_action, goal_action)
        cond = self.normalizer.encode_cond(current_action)
        b = x0.shape[0]
        s = torch.randint(0, self.config.diffusion.train_steps, (b,), generator=generator, device=x0.device)
        eps = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        pred = self.eps(self.encode(current_img, goal_img), cond, self.schedule.add_noise(x0, eps, s), s)
        err = (pred - eps) ** 2
        lp, lr = err[:, :3].sum(-1).mean(), err[:, 3:].sum(-1).mean()
        return self.config.lam * lp + lr, {"loss_p": float(lp.detach()), "loss_r": float(lr.detach())}

    def forward(self, current_img, goal_img, current_action, goal_action, generator=None):
        """:meth:`loss` (so that DistributedDataParallel sees a forward pass)."""
        return self.loss(current_img, goal_img, current_action, goal_action, generator)

    @torch.no_grad()
    def correct(self, current_img, goal_img, current_action, num_samples: int = 1, seed: int | None = 0,
                deterministic: bool = False) -> torch.Tensor:
        """Corrected absolute poses a^o (B, 7) [p, q wxyz] in the robot-base frame.

        ``num_samples`` reverse chains per input are averaged in the standardised space;
        ``seed`` fixes the sampling noise (``None``: the global RNG); ``deterministic`` starts from
        x_T = 0 and adds no noise, so the output is a fixed function of the inputs.
        """
        current_action = current_action[..., :7]
        feat = self.encode(current_img, goal_img)
        cond = self.normalizer.encode_cond(current_action)
        b, k = feat.shape[0], 1 if deterministic else num_samples
        feat, cond = feat.repeat_interleave(k, 0), cond.repeat_interleave(k, 0)
        gen = None
        if seed is not None:
            gen = torch.Generator(device=feat.device).manual_seed(seed)
        if deterministic:
            x = torch.zeros(b * k, 7, device=feat.device)
        else:
            x = torch.randn(b * k, 7, generator=gen, device=feat.device)
        x = self.schedule.sample(lambda xx, s: self.eps(feat, cond, xx, s), x, generator=gen, deterministic=deterministic)
        x = x.view(b, k, 7).mean(1)
        return self.normalizer.decode(current_action, x)
