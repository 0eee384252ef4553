"""Shared fixtures: one state-only env per task for the whole session (making one costs ~0.5 s)."""

from __future__ import annotations

import pytest

from ms_graspcorrect.envs import STOCK_TASK_IDS, make_env, prepare_runtime
from ms_graspcorrect.tasks import TASK_IDS

ALL_TASKS = TASK_IDS + STOCK_TASK_IDS

prepare_runtime()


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
