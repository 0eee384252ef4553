"""A user policy factory for the loader test (``tests.correction.policy_factory:make``)."""

import torch


def make(env):
    """Hold the arm where it is and keep the jaws open."""
    def act(obs):
        qpos = env.unwrapped.agent.robot.get_qpos()[:, :7]
        return torch.cat([qpos, torch.ones(qpos.shape[0], 1)], -1)

    return act


def noisy_solution(env):
    """A user's policy with its own grasp noise: ManiSkill's motion-planning solution for the task,
    grasps shifted by 1 cm and turned by 20 deg (standard deviations)."""
    from ms_graspcorrect.baselines.solution_policies import SolutionPolicy

    return SolutionPolicy(env, 0.01, 20.0, noise_seed=5)
