"""Bad input gives errors that say what is valid."""

from __future__ import annotations

import gymnasium as gym
import pytest

import ms_graspcorrect  # noqa: F401
from ms_graspcorrect.baselines import ExpertConfig, GraspNoise, ScriptedExpert
from ms_graspcorrect.envs import make_env


def test_unknown_reset_option_names_valid_ones(state_env):
    env = state_env("StackBlocks-v1")
    with pytest.raises(ValueError, match=r"Unknown reset option\(s\) \['colour'\].*Valid options: .*'variation'"):
        env.reset(seed=0, options={"colour": "red"})


def test_unknown_variation_lists_variations(state_env):
    env = state_env("InsertPeg-v1")
    with pytest.raises(ValueError, match=r"Unknown variation 'purple'.*\['red', 'green', 'blue'\]"):
        env.reset(seed=0, options={"variation": "purple"})


@pytest.mark.parametrize("seed, err, msg", [
    (-1, ValueError, r"seed must be in \[0, 4294967295\]; got -1"),
    (2**32, ValueError, r"seed must be in \[0, 4294967295\]"),
    (1.5, TypeError, r"seed must be an int"),
    ("7", TypeError, r"seed must be an int"),
    (True, TypeError, r"seed must be an int"),
    ([1, 2], ValueError, r"one per env \(1\)"),
])
def test_impossible_seeds(state_env, seed, err, msg):
    env = state_env("SortShape-v1")
    with pytest.raises(err, match=msg):
        env.reset(seed=seed)


def test_unknown_task_and_kwargs():
    with pytest.raises(ValueError, match=r"Unknown task 'StackBlock-v1'. Available: StackBlocks-v1, "):
        make_env("StackBlock-v1")
    with pytest.raises(ValueError, match=r"robot_uids must be one of \['panda_wristcam', 'panda'\]"):
        gym.make("StackCups-v1", robot_uids="fetch", sim_backend="cpu")
    with pytest.raises(TypeError, match=r"Unknown option\(s\) \['num_blocks'\] for StackBlocksEnv. Valid options: .*'camera_size'"):
        gym.make("StackBlocks-v1", num_blocks=3, sim_backend="cpu")
    with pytest.raises(ValueError, match=r"camera_size must be in \[32, 1024\]"):
        gym.make("StackCups-v1", camera_size=8, sim_backend="cpu")


@pytest.mark.parametrize("kwargs, err, msg", [
    (dict(position=-0.01), ValueError, r"GraspNoise.position must be in \[0, 0.05\]; got -0.01"),
    (dict(position=0.2), ValueError, r"GraspNoise.position must be in \[0, 0.05\]"),
    (dict(yaw_deg=120), ValueError, r"GraspNoise.yaw_deg must be in \[0, 90.0\]"),
    (dict(tilt_deg=50), ValueError, r"GraspNoise.tilt_deg must be in \[0, 45.0\]"),
    (dict(yaw_deg=float("nan")), TypeError, r"GraspNoise.yaw_deg must be a finite number"),
    (dict(position="1cm"), TypeError, r"GraspNoise.position must be a finite number"),
])
def test_invalid_noise(kwargs, err, msg):
    with pytest.raises(err, match=msg):
        GraspNoise(**kwargs)


def test_invalid_noise_scale():
    with pytest.raises(ValueError, match="GraspNoise.position must be in"):
        GraspNoise.scaled(10.0)


def test_expert_needs_joint_position_control():
    env = gym.make("StackBlocks-v1", control_mode="pd_ee_delta_pose", sim_backend="cpu")
    try:
        with pytest.raises(ValueError, match="control_mode='pd_joint_pos'"):
            ScriptedExpert(env)
    finally:
        env.close()


def test_expert_config_validation():
    with pytest.raises(ValueError, match=r"pre-grasp frame \(W=10\) falls in the descent; got descend_steps=5"):
        ExpertConfig(descend_steps=5)
    with pytest.raises(ValueError, match=r"settle_steps=12"):
        ExpertConfig(settle_steps=12)


def test_unsupported_stock_task():
    env = gym.make("PushCube-v1", control_mode="pd_joint_pos", sim_backend="cpu")
    try:
        with pytest.raises(ValueError, match=r"No grasp spec for 'PushCube-v1'. Supported: .*StackCube-v1"):
            ScriptedExpert(env)
    finally:
        env.close()
