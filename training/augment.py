"""The paper's training-time image augmentations in torch: random crop, brightness, contrast,
saturation and hue, on (B, 3, H, W) float images in [0, 1], drawn from an explicit generator.

With ``shared`` (the default) the current and the goal image of a pair get the same crop offset
and the same colour jitter: the correction is encoded in where the object sits in one view
relative to the other, and an independent crop would shift one view against the other by a few
pixels, i.e. corrupt the label.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ms_graspcorrect.gcbc.config import AugmentConfig

# RGB <-> YIQ; hue is a rotation of the IQ (chroma) plane.
_YIQ = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
_RGB = torch.linalg.inv(_YIQ)


def _uniform(n, lo, hi, g):
    return lo + (hi - lo) * torch.rand(n, generator=g)


def _params(cfg: AugmentConfig, b: int, h: int, g) -> dict:
    pad = int(round(cfg.crop_pad * h))
    return dict(
        pad=pad,
        dx=torch.randint(0, 2 * pad + 1, (b,), generator=g), dy=torch.randint(0, 2 * pad + 1, (b,), generator=g),
        brightness=_uniform(b, 1 - cfg.brightness, 1 + cfg.brightness, g),
        contrast=_uniform(b, 1 - cfg.contrast, 1 + cfg.contrast, g),
        saturation=_uniform(b, 1 - cfg.saturation, 1 + cfg.saturation, g),
        hue=_uniform(b, -cfg.hue, cfg.hue, g),
    )


def _apply(img: torch.Tensor, p: dict) -> torch.Tensor:
    b, _, h, w = img.shape
    pad = p["pad"]
    if pad > 0:
        padded = F.pad(img, (pad, pad, pad, pad), mode="replicate")
        img = torch.stack([padded[i, :, p["dy"][i]:p["dy"][i] + h, p["dx"][i]:p["dx"][i] + w] for i in range(b)])
    v = lambda k: p[k].to(img)[:, None, None, None]  # noqa: E731
    img = img * v("brightness")
    gray = (img * torch.tensor([0.299, 0.587, 0.114]).to(img)[None, :, None, None]).sum(1, keepdim=True)
    img = (img - gray.mean((2, 3), keepdim=True)) * v("contrast") + gray.mean((2, 3), keepdim=True)
    gray = (img * torch.tensor([0.299, 0.587, 0.114]).to(img)[None, :, None, None]).sum(1, keepdim=True)
    img = (img - gray) * v("saturation") + gray
    theta = p["hue"].to(img) * 2 * math.pi
    c, s = theta.cos(), theta.sin()
    yiq = torch.einsum("ij,bjhw->bihw", _YIQ.to(img), img)
    i2 = c[:, None, None] * yiq[:, 1] - s[:, None, None] * yiq[:, 2]
    q2 = s[:, None, None] * yiq[:, 1] + c[:, None, None] * yiq[:, 2]
    img = torch.einsum("ij,bjhw->bihw", _RGB.to(img), torch.stack([yiq[:, 0], i2, q2], 1))
    return img.clamp(0, 1)


def augment(current: torch.Tensor, goal: torch.Tensor, cfg: AugmentConfig,
            generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Augmented copies of a batch of current and goal images."""
    if not cfg.enabled:
        return current, goal
    b, _, h, _ = current.shape
    p = _params(cfg, b, h, generator)
    q = p if cfg.shared else _params(cfg, b, h, generator)
    return _apply(current, p), _apply(goal, q)
