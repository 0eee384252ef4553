"""The 1-D temporal U-Net with FiLM conditioning of Diffusion Policy (Chi et al., 2023).

The network ManiSkill's and the original Diffusion Policy baselines use: residual Conv1d blocks
(GroupNorm, Mish) over the action chunk's time axis, each modulated by a FiLM scale and bias from
the diffusion step's sinusoidal embedding concatenated with the observation features.

Written here because no maintained package gives it in a form that fits: diffusers'
``UNet1DModel`` (checked, diffusers 0.43) has no global conditioning input (its
``extra_in_channels`` concatenates channels at every time step, and its blocks take no FiLM
vector), and LeRobot's copy needs torchvision, which pulls a CUDA torch here.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalEmbedding(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freq = torch.exp(torch.arange(half, device=t.device) * -(math.log(10000.0) / (half - 1)))
        arg = t.float()[:, None] * freq[None]
        return torch.cat([arg.sin(), arg.cos()], -1)


def _conv_block(c_in: int, c_out: int, kernel: int, groups: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2), nn.GroupNorm(groups, c_out), nn.Mish())


class FiLMResidualBlock(nn.Module):
    """Two conv blocks; the first's output scaled and shifted per channel by the condition."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int = 5, groups: int = 8):
        super().__init__()
        self.blocks = nn.ModuleList([_conv_block(c_in, c_out, kernel, groups), _conv_block(c_out, c_out, kernel, groups)])
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, bias = self.film(cond)[..., None].chunk(2, dim=1)
        out = self.blocks[0](x) * scale + bias
        return self.blocks[1](out) + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """``forward(sample (B, T, action_dim), timestep (B,), cond (B, cond_dim)) -> (B, T, action_dim)``.

    ``T`` must be divisible by ``2 ** (len(down_dims) - 1)`` (16 with the default three levels)."""

    def __init__(self, action_dim: int, cond_dim: int, down_dims: tuple[int, ...] = (64, 128, 256),
                 step_embed_dim: int = 64, kernel: int = 5, groups: int = 8):
        super().__init__()
        self.step_embed = nn.Sequential(SinusoidalEmbedding(step_embed_dim), nn.Linear(step_embed_dim, 4 * step_embed_dim),
                                        nn.Mish(), nn.Linear(4 * step_embed_dim, step_embed_dim))
        c = step_embed_dim + cond_dim
        dims = [action_dim, *down_dims]
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
            last = i == len(down_dims) - 1
            self.down.append(nn.ModuleList([FiLMResidualBlock(a, b, c, kernel, groups), FiLMResidualBlock(b, b, c, kernel, groups),
                                            nn.Conv1d(b, b, 3, stride=2, padding=1) if not last else nn.Identity()]))
        self.mid = nn.ModuleList([FiLMResidualBlock(down_dims[-1], down_dims[-1], c, kernel, groups) for _ in range(2)])
        self.up = nn.ModuleList()
        for a, b in zip(reversed(down_dims[1:]), reversed(down_dims[:-1])):
            self.up.append(nn.ModuleList([FiLMResidualBlock(2 * a, b, c, kernel, groups), FiLMResidualBlock(b, b, c, kernel, groups),
                                          nn.ConvTranspose1d(b, b, 4, stride=2, padding=1)]))
        self.out = nn.Sequential(_conv_block(down_dims[0], down_dims[0], kernel, groups), nn.Conv1d(down_dims[0], action_dim, 1))
        self.levels = len(down_dims)

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        if sample.shape[1] % (2 ** (self.levels - 1)):
            raise ValueError(f"the chunk's length {sample.shape[1]} must be divisible by {2 ** (self.levels - 1)}")
        timestep = torch.as_tensor(timestep, device=sample.device).expand(sample.shape[0])
        g = torch.cat([self.step_embed(timestep), cond], -1)
        x = sample.transpose(1, 2)
        skips = []
        for res1, res2, down in self.down:
            x = res2(res1(x, g), g)
            skips.append(x)
            x = down(x)
        for res in self.mid:
            x = res(x, g)
        for res1, res2, up in self.up:
            x = torch.cat([x, skips.pop()], 1)
            x = up(res2(res1(x, g), g))
        return self.out(x).transpose(1, 2)
