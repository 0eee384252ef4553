"""A tiny real pair dataset (4 InsertPeg-v1 pairs, simulator and renderer), made once per session
the way an interrupted, resumed and extended run makes it: seeds 0 and 2 are interrupted after one
seed and resumed, then all four are asked for (two new), then asked for again (none new)."""

from __future__ import annotations

import pytest
import torch

from ms_graspcorrect.training import pairs
from ms_graspcorrect.gcbc.config import ModelConfig, TrainConfig

TASK = "InsertPeg-v1"
SEEDS = range(4)


@pytest.fixture(scope="session")
def pair_root(tmp_path_factory, state_env):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("pairs")
    env = state_env(TASK)
    log = {}
    log["interrupted"] = pairs.generate(TASK, root, SEEDS[::2], chunk_size=1, limit=1, progress=False, env=env)
    log["resumed"] = pairs.generate(TASK, root, SEEDS[::2], chunk_size=1, progress=False, env=env)
    log["extended"] = pairs.generate(TASK, root, SEEDS, chunk_size=2, progress=False, env=env)
    log["rerun"] = pairs.generate(TASK, root, SEEDS, chunk_size=2, progress=False, env=env)
    return root, log


def tiny_config(**kw) -> TrainConfig:
    """A model small enough to train a few hundred steps in seconds on one core."""
    base = dict(model=ModelConfig(image_size=32, widths=(8, 16), blocks=(1, 1), stem="small", mlp_hidden=64,
                                  time_embed=16),
                lr=5e-3, warmup_steps=10, batch_size=16, steps=20, test_every=1000, log_every=5, checkpoint_every=1000)
    base.update(kw)
    return TrainConfig(**base)
