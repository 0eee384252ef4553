from __future__ import annotations

import torch

from ms_graspcorrect.kinematics import PandaIK

HOME = torch.tensor([0.0, 0.3, 0.0, -2.0, 0.0, 2.3, 0.785])


def test_jacobian_matches_pytorch_kinematics():
    ik = PandaIK()
    q = HOME + 0.3 * torch.randn(4, 7, generator=torch.Generator().manual_seed(0))
    j_ours, m_ours = ik.jacobian(q)
    j_pk, m_pk = ik.chain.jacobian(q, ret_eef_pose=True)
    torch.testing.assert_close(j_ours, j_pk, atol=1e-5, rtol=0)
    torch.testing.assert_close(m_ours, m_pk, atol=1e-6, rtol=0)


def test_batched_ik_reaches_forward_kinematics_targets():
    ik = PandaIK(max_iterations=50)
    gen = torch.Generator().manual_seed(1)
    q_goal = HOME + 0.25 * torch.randn(8, 7, generator=gen)
    p, r = ik.forward(q_goal)
    import pytorch_kinematics as pk

    res = ik.solve(p, pk.matrix_to_quaternion(r), HOME.expand(8, 7))
    assert res.converged.all(), (res.pos_error, res.rot_error)
    p2, _ = ik.forward(res.qpos)
    assert float((p2 - p).norm(dim=-1).max()) < 1e-3
    assert torch.all(res.qpos >= ik.lower - 1e-6) and torch.all(res.qpos <= ik.upper + 1e-6)


def test_unreachable_target_is_reported_not_raised():
    ik = PandaIK(max_iterations=20)
    p, r = ik.forward(HOME[None])
    import pytorch_kinematics as pk

    res = ik.solve(p + torch.tensor([[2.0, 0.0, 0.0]]), pk.matrix_to_quaternion(r), HOME[None])
    assert not res.converged.any() and float(res.pos_error[0]) > 0.5
