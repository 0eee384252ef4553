"""A user policy factory for the loader test (``tests.correction.policy_factory:make``)."""

import torch


def make(env):
    """Hold the arm where it is and keep the jaws open."""
    def act(obs):
        qpos = env.unwrapped.agent.robot.get_qpos()[:, :7]
        return torch.cat([qpos, torch.ones(qpos.shape[0], 1)], -1)

    return act
