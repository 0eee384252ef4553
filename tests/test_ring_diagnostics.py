"""benchmarks/ring_in_hand.py's ``--open-as-assessed``: the re-grasp opens the jaws to the
fingers' opening at t(g), the one the stability model judged, in both of the correction's plans."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from ms_graspcorrect.correction import hook as hook_module
from ms_graspcorrect.correction import look_again

RING_IN_HAND = Path(__file__).resolve().parents[1] / "benchmarks" / "ring_in_hand.py"


def _ring_in_hand():
    spec = importlib.util.spec_from_file_location("ring_in_hand", RING_IN_HAND)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _set_fingers(env, half: float) -> None:
    robot = env.unwrapped.agent.robot
    q = robot.get_qpos().clone()
    q[:, -2:] = half
    robot.set_qpos(q)


def test_open_as_assessed_opens_to_the_fingers_at_the_grasp_moment(state_env, monkeypatch):
    env = state_env("InsertPeg-v2")
    env.reset(seed=0)
    calls = []

    def record(*args, **kwargs):
        calls.append(args[5])  # the opening command
        return None, 0

    monkeypatch.setattr(hook_module, "plan_regrasp", record)
    monkeypatch.setattr(look_again, "plan_regrasp", record)  # both restored after the test
    _ring_in_hand().open_as_assessed(env)
    cfg = env.unwrapped.agent.controller.controllers["gripper"].config
    to_half = lambda cmd: cfg.lower + (cmd + 1) / 2 * (cfg.upper - cfg.lower)  # noqa: E731
    pose = np.eye(4)

    _set_fingers(env, 0.018)  # the policy's fingers, lagging behind its open command at t(g)
    hook_module.plan_regrasp(env, None, 0, pose, pose, 0.3, -1.0, 0.1, 5, 5, 5, 0)
    assert abs(to_half(calls[-1]) - 0.018) < 1e-5
    assert calls[-1] < 0.3

    _set_fingers(env, 0.03)  # the hand opened meanwhile: the second look's plan keeps t(g)'s opening
    look_again.plan_regrasp(env, None, 0, pose, pose, 0.3, -1.0, 0.1, 5, 5, 5, retreat=False)
    assert abs(to_half(calls[-1]) - 0.018) < 1e-5

    hook_module.plan_regrasp(env, None, 0, pose, pose, -0.5, -1.0, 0.1, 5, 5, 5, 0)
    assert calls[-1] == -0.5  # never wider than the policy's own command
