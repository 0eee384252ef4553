"""Configuration of the GCBC policy and its training, with the paper's preset and a CPU preset.

``paper``: what appendix A.2 states (ResNet-34 with GroupNorm, 3 x 256 Swish MLP, lambda = 0.2,
Adam 5e-4, 2,000 warm-up steps, batch 256) at the hand camera's native 128 x 128.

``cpu``: the same model family sized to train on all five tasks on one CPU core in under an
hour: 64 x 64 images, a ResNet-18 layout ([2,2,2,2] BasicBlocks) at quarter width (16..128
channels) behind a single 3x3/2 stem conv, batch 64, 200 warm-up steps, 5,000 steps. The
encoder costs ~1/50 of ResNet-34's FLOPs at 128 x 128 (99-215 samples/s measured on one core of
this machine); ~1,000 training pairs do not need more capacity, and
the MLP head, loss, optimiser and diffusion are exactly the paper preset's.

What the paper leaves open and is chosen here (``docs/gcbc.md`` says why): the noise schedule
(``squaredcos_cap_v2``, 100 training steps), the sampler (full DDPM reverse chain by default,
DDIM optional), the pooling of the encoder (spatial softmax), the action parameterisation
(``relative``: the correction in the current TCP frame).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace


@dataclass(frozen=True)
class ModelConfig:
    image_size: int = 128
    """Images are resized (area) to this square size before the encoder."""
    widths: tuple[int, ...] = (64, 128, 256, 512)
    """Channels of the ResNet stages."""
    blocks: tuple[int, ...] = (3, 4, 6, 3)
    """BasicBlocks per stage; (3, 4, 6, 3) is ResNet-34."""
    stem: str = "imagenet"
    """'imagenet': 7x7/2 conv + 3x3/2 max-pool (/4); 'small': one 3x3/2 conv (/2, for small images)."""
    pool: str = "spatial_softmax"
    """'spatial_softmax' (expected keypoint x, y per channel) or 'avg' (global average)."""
    mlp_hidden: int = 256
    mlp_layers: int = 3
    """Hidden layers of the Swish MLP that predicts the noise."""
    time_embed: int = 64
    """Size of the sinusoidal diffusion-step embedding."""
    action: str = "relative"
    """Diffused variable: 'relative' (correction in the current TCP frame) or 'absolute' (a*)."""


@dataclass(frozen=True)
class DiffusionConfig:
    schedule: str = "squaredcos_cap_v2"
    """'squaredcos_cap_v2' (cosine, Nichol & Dhariwal) or 'linear' (DDPM's, scaled to train_steps)."""
    train_steps: int = 100
    inference: str = "ddpm"
    """'ddpm': the full ancestral reverse chain; 'ddim': deterministic DDIM with inference_steps."""
    inference_steps: int = 10
    """Steps of the DDIM sampler (ignored by 'ddpm')."""
    clip_sample: float = 5.0
    """Clamp the predicted clean sample (standardised units) to +-clip_sample; 0 disables."""


@dataclass(frozen=True)
class AugmentConfig:
    enabled: bool = True
    crop_pad: float = 0.0625
    """Random crop: pad by this fraction of the side (replicate) and crop back at a random offset."""
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.05
    shared: bool = True
    """Same crop and colour jitter for the current and the goal image (see docs/gcbc.md)."""


@dataclass(frozen=True)
class TrainConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    lam: float = 0.2
    """Weight of the position-noise term of the loss (the paper's lambda)."""
    lr: float = 5e-4
    warmup_steps: int = 2000
    lr_schedule: str = "constant"
    """After the linear warm-up: 'constant' (the paper) or 'cosine' (decay to 0 at ``steps``,
    diffusers' ``get_cosine_schedule_with_warmup``, as Diffusion Policy trains)."""
    batch_size: int = 256
    steps: int = 20000
    weight_decay: float = 0.0
    grad_clip: float = 0.0
    """Clip the gradient norm (0 disables)."""
    reverse_pairs: bool = False
    """Also train on every pair reversed (clean view as current, noisy view as goal, target a)."""
    goal: str = "real"
    """Goal image: 'real' (the clean episode's t(g) frame) or 'composed' (dataset goal_composed)."""
    test_every: int = 5
    """Held-out split by seed: seeds with seed % test_every == test_every - 1 are test."""
    seed: int = 0
    log_every: int = 50
    checkpoint_every: int = 500


def paper_preset() -> TrainConfig:
    return TrainConfig()


def cpu_preset() -> TrainConfig:
    return TrainConfig(
        model=ModelConfig(image_size=64, widths=(16, 32, 64, 128), blocks=(2, 2, 2, 2), stem="small"),
        warmup_steps=200, batch_size=64, steps=5000,
    )


PRESETS = {"paper": paper_preset, "cpu": cpu_preset}


def to_dict(config: TrainConfig) -> dict:
    return asdict(config)


def from_dict(d: dict) -> TrainConfig:
    """Inverse of :func:`to_dict`; lists become tuples, unknown keys are an error."""
    def build(cls, data):
        names = {f.name: f for f in fields(cls)}
        unknown = set(data) - set(names)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} keys {sorted(unknown)}")
        kw = {}
        for k, v in data.items():
            sub = {"model": ModelConfig, "diffusion": DiffusionConfig, "augment": AugmentConfig}.get(k)
            if cls is TrainConfig and sub is not None:
                kw[k] = build(sub, v)
            else:
                kw[k] = tuple(v) if isinstance(v, list) else v
        return cls(**kw)
    return build(TrainConfig, d)


__all__ = ["AugmentConfig", "DiffusionConfig", "ModelConfig", "PRESETS", "TrainConfig", "cpu_preset", "from_dict",
           "paper_preset", "replace", "to_dict"]
