"""Every task of this package is made, reset, stepped and rendered, and is reproducible by seed."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import ms_graspcorrect  # noqa: F401  (registers the tasks)
from ms_graspcorrect.tasks import TASK_IDS, V2_TASK_IDS


def scene_state(env) -> np.ndarray:
    return env.unwrapped.get_state().cpu().numpy()


@pytest.mark.parametrize("task", TASK_IDS + V2_TASK_IDS)
def test_same_seed_same_scene(task, state_env):
    env = state_env(task)
    env.reset(seed=3)
    a, desc_a = scene_state(env), env.unwrapped.task_description
    env.reset(seed=4)
    b = scene_state(env)
    env.reset(seed=3)
    np.testing.assert_allclose(scene_state(env), a, atol=1e-6)
    assert env.unwrapped.task_description == desc_a
    assert not np.allclose(a, b), "different seeds gave the same scene"


@pytest.mark.parametrize("task", TASK_IDS + V2_TASK_IDS)
def test_step_and_grasp_interface(task, state_env):
    env = state_env(task)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape[0] == 1 and torch.isfinite(obs).all()
    assert set(info) >= {"success", "is_placed", "is_grasped", "is_static"}
    assert not bool(info["success"][0]), "a random action solved the task: the success check is too loose"
    assert torch.isfinite(reward).all()
    grasp = u.reference_grasp()
    assert grasp.p.shape == (1, 3) and grasp.q.shape == (1, 4)
    # Top-down: the TCP's approach axis (local z) points down.
    w, x, y, z = grasp.q[0].tolist()
    approach_z = 1 - 2 * (x * x + y * y)
    assert approach_z < -0.99
    # The grasp is on the target: within 5 cm of its origin in xy.
    assert torch.linalg.norm(grasp.p[0, :2] - u.target_actor_pose.p[0, :2]) < 0.05
    waypoints = u.placement_waypoints()
    assert len(waypoints) >= 1 and waypoints[-1].p.shape == (1, 3)
    desc = u.task_description
    assert len(desc) == 1 and isinstance(desc[0], str) and len(desc[0]) > 10


@pytest.mark.parametrize("task", TASK_IDS + V2_TASK_IDS)
def test_descriptions_vary_across_seeds(task, state_env):
    env = state_env(task)
    seen = set()
    for seed in range(12):
        env.reset(seed=seed)
        seen.add(env.unwrapped.task_description[0])
    assert len(seen) >= 3


@pytest.mark.parametrize("task", TASK_IDS + V2_TASK_IDS)
def test_variation_option_selects_target(task, state_env):
    env = state_env(task)
    u = env.unwrapped
    for name in u.VARIATIONS:
        env.reset(seed=0, options={"variation": name})
        assert u.VARIATIONS[int(u.variation_index[0])] == name
        # A compound variation ("red-3": colour and count) names each part.
        assert all(part in u.task_description[0] for part in name.split("-"))


@pytest.mark.parametrize("task", TASK_IDS + V2_TASK_IDS)
def test_render_all_cameras(task):
    env = gym.make(task, obs_mode="rgb+depth+segmentation", control_mode="pd_joint_pos", sim_backend="cpu",
                   render_mode="rgb_array")
    try:
        obs, _ = env.reset(seed=1)
        sensors = obs["sensor_data"]
        assert set(sensors) == {"hand_camera", "top_camera"}
        for name, data in sensors.items():
            assert data["rgb"].shape == (1, 128, 128, 3) and data["rgb"].dtype == torch.uint8
            assert data["depth"].shape == (1, 128, 128, 1)
            assert data["segmentation"].shape == (1, 128, 128, 1)
            assert data["rgb"].float().std() > 5, f"{name} rendered a flat image"
        target = int(env.unwrapped.target_segmentation_id[0])
        top_seg = sensors["top_camera"]["segmentation"][0, ..., 0]
        # A 2 cm SortShape-v2 shape covers 12-16 pixels of the 128 x 128 top camera.
        assert (top_seg == target).sum() >= 8, "the grasp target is not visible from the top camera at reset"
        assert set(obs["sensor_param"]["top_camera"]) >= {"intrinsic_cv", "extrinsic_cv", "cam2world_gl"}
        view = env.render()
        assert view.shape == (1, 512, 512, 3)
    finally:
        env.close()


def test_dense_reward_rises_to_the_success_bonus(state_env):
    from ms_graspcorrect.baselines import ScriptedExpert

    env = state_env("StackBlocks-v1")
    expert = ScriptedExpert(env)
    env.reset(seed=0)
    expert.reset(0)
    rewards = []
    for _ in range(expert.horizon):
        _, reward, _, _, info = env.step(expert.act())
        rewards.append(float(reward[0]))  # ManiSkill's default: normalized_dense, in [0, 1]
    assert bool(info["success"][0])
    assert rewards[-1] == 1.0 and rewards[0] < 0.4
    grasped = rewards[expert.grasp_step + 10]
    assert rewards[0] < grasped < 1.0, "holding the block should pay more than reaching for it"
    dense = env.unwrapped.compute_dense_reward(None, None, env.unwrapped.evaluate())
    assert float(dense[0]) == 5.0
