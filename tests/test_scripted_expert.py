"""The scripted experts solve their tasks, and their grasp perturbation is reproducible."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.tasks import TASK_IDS

from .conftest import ALL_TASKS


@pytest.mark.parametrize("task", ALL_TASKS)
def test_clean_expert_solves_seeds(task, state_env):
    expert = ScriptedExpert(state_env(task))
    results = [expert.run_episode(seed) for seed in range(3)]
    successes = sum(bool(r.success[0]) for r in results)
    # Stock PegInsertionSide is hard for a scripted expert (ManiSkill's own solution: 4/10), and
    # PlugCharger's pins often jam at the receptacle (50% clean on 10 seeds, docs/experts.md).
    needed = 1 if task in ("PegInsertionSide-v1", "PlugCharger-v1") else 2
    assert successes >= needed, f"{task}: clean expert solved {successes}/3 seeds"
    for r in results:
        assert r.grasp_step > 10 and r.steps <= 300
        assert not r.ik_failed.any()
        np.testing.assert_array_equal(r.noise_offset, 0.0)


@pytest.mark.parametrize("task", ["StackBlocks-v1", "InsertPeg-v1"])
def test_perturbed_grasp_is_reproducible(task, state_env):
    env = state_env(task)
    noise = GraspNoise()
    a = ScriptedExpert(env, noise=noise, noise_seed=7)
    env.reset(seed=5)
    a.reset(5)
    plan_a, offset_a = a._plan.clone(), a.noise_offset.copy()
    b = ScriptedExpert(env, noise=noise, noise_seed=7)
    env.reset(seed=5)
    b.reset(5)
    torch.testing.assert_close(b._plan, plan_a, rtol=0, atol=0)
    np.testing.assert_array_equal(b.noise_offset, offset_a)
    # Another episode seed or noise seed gives another offset.
    env.reset(seed=6)
    b.reset(6)
    assert not np.allclose(b.noise_offset, offset_a)
    c = ScriptedExpert(env, noise=noise, noise_seed=8)
    env.reset(seed=5)
    c.reset(5)
    assert not np.allclose(c.noise_offset, offset_a)


def test_noisy_grasp_differs_from_clean_only_until_it_is_corrected(state_env):
    """The executed grasp is offset; the waypoints after it are planned from the intended one."""
    env = state_env("StackBlocks-v1")
    clean, noisy = ScriptedExpert(env), ScriptedExpert(env, noise=GraspNoise(position=0.02, yaw_deg=10))
    env.reset(seed=2)
    clean.reset(2)
    noisy.reset(2)
    assert abs(clean.grasp_step - noisy.grasp_step) <= 3  # only the approach's length differs
    from ms_graspcorrect.kinematics import PandaIK

    ik = PandaIK()
    p_clean, _ = ik.forward(clean._plan[clean.grasp_step, :, :7])
    p_noisy, _ = ik.forward(noisy._plan[noisy.grasp_step, :, :7])
    shift = float(torch.linalg.norm(p_clean - p_noisy))
    assert 0.001 < shift <= 0.0201, f"executed grasp moved {shift:.4f} m"
    # The release pose is the same in both plans: the policy does not know it grasped badly.
    p_clean_end, _ = ik.forward(clean._plan[-1, :, :7])
    p_noisy_end, _ = ik.forward(noisy._plan[-1, :, :7])
    assert float(torch.linalg.norm(p_clean_end - p_noisy_end)) < 0.002


def test_noise_distribution_bounds_and_scaling():
    rng = lambda: np.random.default_rng(0)  # noqa: E731
    noise = GraspNoise(position=0.03, yaw_deg=20, tilt_deg=10)
    offset, quat = noise.sample(rng(), 2000)
    r = torch.linalg.norm(offset, dim=-1)
    assert float(r.max()) <= 0.03 + 1e-7 and float(r.mean()) > 0.015  # uniform by area: mean 2/3 R
    assert torch.all(offset[:, 2] == 0)
    angle = 2 * torch.arccos(quat[:, 0].abs().clamp(max=1))
    assert float(angle.max()) <= np.radians(np.hypot(20, 10)) + 1e-4
    half, _ = GraspNoise.scaled(0.5, noise).sample(rng(), 2000)
    torch.testing.assert_close(half, offset * 0.5)
    zero_offset, zero_quat = GraspNoise.none().sample(rng(), 3)
    assert torch.all(zero_offset == 0) and torch.allclose(zero_quat, torch.tensor([1.0, 0, 0, 0]).expand(3, 4))


@pytest.mark.parametrize("task", TASK_IDS)
def test_large_grasp_noise_breaks_the_task(task, state_env):
    """Grasp-critical: with the largest noise the expert fails most seeds."""
    expert = ScriptedExpert(state_env(task), noise=GraspNoise(position=0.04, yaw_deg=30))
    successes = sum(bool(expert.run_episode(seed).success[0]) for seed in range(3))
    assert successes <= 1


def test_an_aware_expert_plans_the_placement_from_the_grasp_it_made(state_env):
    """Default: the lift and placement keep the intended object-to-hand transform; ``aware``: the
    executed one, so the waypoints move with the grasp noise."""
    env = state_env("StackBlocks-v1")
    plans = {}
    for aware in (False, True):
        expert = ScriptedExpert(env, noise=GraspNoise(), aware=aware)
        env.reset(seed=3)
        expert.reset(3)
        grasp, lift, place = (expert.segments[k][0] for k in (1, 4, -1))
        plans[aware] = (grasp.p[0], lift.p[0], grasp.q[0], lift.q[0], place.p[0])
    grasp, lift, gq, lq, _ = plans[True]
    torch.testing.assert_close(lift[:2], grasp[:2])  # straight up from the executed grasp
    torch.testing.assert_close(lq, gq)
    offset = float((plans[False][1][:2] - plans[True][1][:2]).norm())
    assert 0.001 < offset <= GraspNoise().position + 1e-6  # the noise moved the aware plan
    assert float((plans[False][4] - plans[True][4]).norm()) > 0.001
