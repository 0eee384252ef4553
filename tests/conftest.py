"""Shared fixtures: one state-only env per task for the whole session (making one costs ~0.5 s)."""

from __future__ import annotations

import os

import pytest
import torch

from ms_graspcorrect.envs import STOCK_TASK_IDS, make_env, prepare_runtime
from ms_graspcorrect.tasks import TASK_IDS

ALL_TASKS = TASK_IDS + STOCK_TASK_IDS

prepare_runtime()

if os.environ.get("PYTEST_XDIST_WORKER"):
    # One thread a worker (and for the processes tests start): two workers with two torch threads
    # each on two cores made the Diffusion Policy's training fixture 6x slower (337 s against 51).
    os.environ["OMP_NUM_THREADS"] = "1"
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def state_env():
    """``state_env(task)`` -> a cached state-only env with joint-position control."""
    cache = {}

    def get(task: str):
        if task not in cache:
            cache[task] = make_env(task)
        return cache[task]

    yield get
    for env in cache.values():
        env.close()
