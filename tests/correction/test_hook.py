"""The hook end to end in the real simulator: trigger, stages, execution per control mode, fail-safe."""

from __future__ import annotations

import json

import numpy as np
import torch
import pytest

from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.correction import CorrectionConfig, GraspCorrect, control_action
from ms_graspcorrect.detection.detector import DetectionConfig, GraspDetector
from ms_graspcorrect.detection.selectors import VLMSelector
from ms_graspcorrect.detection.vlm import OpenAIChatVLM, VLMConfig
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.evaluation.goal import hidden
from tests.detection.chat_server import ChatServer


def run(env, hooked, seed, noise=GraspNoise(), extra_steps=30):
    """The noisy expert's episode through ``hooked``; returns (records, final info, TCP after each step)."""
    expert = ScriptedExpert(env, noise=noise)
    hooked.reset(seed=seed)
    expert.reset(seed)
    records, tcps, info = [], [], {}
    for _ in range(expert.horizon + extra_steps):
        _, _, _, _, info = hooked.step(expert.act())
        records += info.get("graspcorrect", [])
        tcps.append(env.unwrapped.agent.tcp.pose.to_transformation_matrix()[0].cpu().numpy())
    return records, info, tcps


def test_stock_task_end_to_end_with_logs_and_rerun(tmp_path):
    env = make_env("PickCube-v1", max_episode_steps=400)
    cfg = CorrectionConfig(strategy="proposal", log_dir=str(tmp_path / "log"), rerun_path=str(tmp_path / "rec.rrd"))
    hooked = GraspCorrect(env, cfg)
    records, info, tcps = run(env, hooked, seed=1)
    starts = [r for r in records if r["outcome"] == "pending"]
    done = [r for r in records if r["outcome"] == "corrected"]
    assert len(starts) == 1 and len(done) == 1, records
    rec = done[0]
    assert rec["target"] == "cube" and rec["detection_ok"] and rec["goal_ok"]
    assert set(rec["seconds"]) >= {"frames", "perception", "detection", "goal", "route", "action", "plan", "total"}
    # When the jaws close, the TCP stands at the corrected pose (within 1 cm).
    end = tcps[rec["step"] + rec["executed_steps"] - 1]
    assert np.linalg.norm(end[:3, 3] - np.asarray(rec["corrected_tcp"])[:3, 3]) < 0.01
    log = [json.loads(line) for line in (tmp_path / "log" / "corrections.jsonl").read_text().splitlines()]
    assert [r["outcome"] for r in log] == ["corrected"]
    images = list((tmp_path / "log" / "images").glob("*/*.png"))
    assert {"pre_grasp.png", "grasp.png", "goal.png"} <= {p.name for p in images}
    hooked.close()
    assert (tmp_path / "rec.rrd").stat().st_size > 10_000
    env.close()


class OffsetRoute:
    """A route whose corrected pose is the policy's own, moved by ``offset`` (m, world)."""

    needs_goal_image = False

    def __init__(self, offset):
        self.name, self.offset = "offset", np.asarray(offset)

    def corrected_pose(self, ctx):
        pose = ctx.tcp_world.copy()
        pose[:3, 3] += self.offset
        return pose


FAR = [1.5, 0.0, 0.0]  # 1.5 m in front of the robot: out of reach
NEAR = [0.0, 0.002, 0.0]  # 2 mm to the side: inside the dead band


def _policy_trajectory(env, seed):
    expert = ScriptedExpert(env, noise=GraspNoise())
    env.reset(seed=seed)
    expert.reset(seed)
    for _ in range(expert.grasp_step + 5):
        env.step(expert.act())
    return env.unwrapped.agent.tcp.pose.p[0].cpu().numpy(), expert.grasp_step


def _assert_kept(env, hooked, seed, reason):
    records, info, tcps = run(env, hooked, seed=seed)
    assert [r["outcome"] for r in records] == ["kept-policy-grasp"], records
    assert reason in records[0]["reason"]
    assert not hooked.correcting.any()
    # The policy's own grasp went ahead: the TCP follows the unhooked run.
    plain, grasp_step = _policy_trajectory(env, seed)
    assert records[0]["step"] == grasp_step
    np.testing.assert_allclose(tcps[grasp_step + 4][:3, 3], plain, atol=2e-3)


def test_unreachable_pose_keeps_the_policy_grasp(state_env):
    env = state_env("StackBlocks-v1")
    hooked = GraspCorrect(env, CorrectionConfig(strategy="proposal", max_shift=5.0, max_turn_deg=180.0), route=OffsetRoute(FAR))
    _assert_kept(env, hooked, seed=2, reason="unreachable")


def test_too_far_a_correction_is_refused(state_env):
    env = state_env("StackBlocks-v1")
    hooked = GraspCorrect(env, CorrectionConfig(strategy="proposal"), route=OffsetRoute(FAR))
    _assert_kept(env, hooked, seed=2, reason="too far")


def test_a_correction_inside_the_dead_band_keeps_the_policy_grasp(state_env):
    env = state_env("StackBlocks-v1")
    hooked = GraspCorrect(env, CorrectionConfig(strategy="proposal"), route=OffsetRoute(NEAR))
    _assert_kept(env, hooked, seed=2, reason="already-stable")
    assert hooked.records[-1].shift_mm == pytest.approx(2.0, abs=0.1)


def test_an_object_the_camera_cannot_see_is_left_to_the_policy(state_env):
    """The target is invisible to the cameras (its render body hidden): the perception-only
    trigger sees nothing between the jaws, so there is no grasp moment and the policy's grasp
    goes ahead untouched."""
    env = state_env("StackBlocks-v1")
    hooked = GraspCorrect(env, CorrectionConfig())
    hooked.reset(seed=3)
    with hidden(env, [int(env.unwrapped.target_segmentation_id[0])]):
        records, _, tcps = run(env, hooked, seed=3)
    assert records == [] and not hooked.records
    plain, grasp_step = _policy_trajectory(env, 3)
    np.testing.assert_allclose(tcps[grasp_step + 4][:3, 3], plain, atol=2e-3)


def test_detection_failure_keeps_the_policy_grasp(state_env):
    """The detector finds no contacts on the target (PIVOT-style sampling over the whole image,
    one round: the chosen points miss the block), so the route has no grasp and the policy's is
    kept, with the reason."""
    env = state_env("StackBlocks-v1")
    blind = DetectionConfig(object_aware_sampling=False, rounds=1, num_candidates=4, top_n=1, sigma0=1.0)
    hooked = GraspCorrect(env, CorrectionConfig(strategy="proposal"), detector=GraspDetector(config=blind))
    _assert_kept(env, hooked, seed=3, reason="detection failed")


def test_vlm_timeout_over_budget_keeps_the_policy_grasp(state_env):
    env = state_env("StackBlocks-v1")
    with ChatServer() as server:
        server.script = [("sleep", 1.0)] * 20
        # Every call waits out its timeout (no breaker: this test is about the stage budget).
        vlm = OpenAIChatVLM(VLMConfig(base_url=server.url, model="m", api_key="", timeout_s=0.2, max_retries=0,
                                      failure_threshold=1000))
        hooked = GraspCorrect(env, CorrectionConfig(strategy="proposal", stage_budget_s=1.0),
                              detector=GraspDetector(selector=VLMSelector(vlm)))
        _assert_kept(env, hooked, seed=2, reason="time budget")
        assert len(server.requests) >= 1


@pytest.mark.parametrize("mode", ["pd_joint_pos", "pd_joint_delta_pos", "pd_ee_pose", "pd_ee_delta_pose"])
def test_execution_in_every_control_mode(mode):
    env = make_env("PickCube-v1", control_mode=mode, max_episode_steps=400)
    joint_env = make_env("PickCube-v1", max_episode_steps=400)  # plans the expert's joint targets
    hooked = GraspCorrect(env, CorrectionConfig(route="oracle", compose_goal=False))
    expert = ScriptedExpert(joint_env, noise=GraspNoise())
    hooked.reset(seed=4)
    joint_env.reset(seed=4)
    expert.reset(4)
    records, tcps = [], []
    for _ in range(expert.horizon):
        a = control_action(env, hooked.ik, expert.act())
        _, _, _, _, info = hooked.step(a)
        records += info.get("graspcorrect", [])
        tcps.append(env.unwrapped.agent.tcp.pose.to_transformation_matrix()[0].cpu().numpy())
    done = [r for r in records if r["outcome"] == "corrected"]
    assert len(done) == 1, records
    end = tcps[done[0]["step"] + done[0]["executed_steps"] - 1]
    target = np.asarray(done[0]["corrected_tcp"])
    assert np.linalg.norm(end[:3, 3] - target[:3, 3]) < 0.012, mode
    turn = np.degrees(np.arccos(np.clip((np.trace(end[:3, :3].T @ target[:3, :3]) - 1) / 2, -1, 1)))
    assert turn < 6, mode
    env.close()
    joint_env.close()


def test_unsupported_control_mode_and_missing_camera_are_named():
    with pytest.raises(ValueError, match="pd_ee_delta_pos'"):
        GraspCorrect(make_env("PickCube-v1", control_mode="pd_ee_delta_pos"))
    with pytest.raises(ValueError, match="panda_wristcam"):
        GraspCorrect(make_env("PickCube-v1", robot_uids="panda"))
    with pytest.raises(FileNotFoundError, match="nope.pt: checkpoint not found"):
        GraspCorrect(make_env("PickCube-v1"), CorrectionConfig(route="gcbc", checkpoint="/nonexistent/nope.pt"))
    shipped = GraspCorrect(make_env("PickCube-v1"), CorrectionConfig(route="gcbc"))  # no path: the package's weights
    assert shipped.route.name == "gcbc" and "PickCube-v1" in shipped.route.policy.tasks


def test_trigger_waits_for_the_grasp(state_env):
    """No correction fires while the jaws are open and approaching, and none after they closed
    (with the joint-only snapshots)."""
    env = state_env("StackBlocks-v1")
    hooked = GraspCorrect(env, CorrectionConfig(route="oracle", compose_goal=False, snapshot="robot", keep_images=True))
    expert = ScriptedExpert(env, noise=GraspNoise())
    hooked.reset(seed=5)
    expert.reset(5)
    steps = []
    for t in range(expert.horizon):
        _, _, _, _, info = hooked.step(expert.act())
        steps += [(t, r["outcome"]) for r in info.get("graspcorrect", [])]
    assert steps[0] == (expert.grasp_step, "pending") and len(steps) == 2
    assert steps[1][1] == "corrected"  # the joint-only snapshot path rendered its pre-grasp frame
    assert hooked.records[-1].pre_frame_steps == 10 and hooked.records[-1].images["pre_grasp"].shape == (128, 128, 3)



def test_packed_physx_snapshot_renders_the_same_pre_grasp_frame_as_the_state_dict(state_env):
    """The default ring (packed PhysX state, a few us a step) gives the same o_t(g)-W, pixel for
    pixel, as ManiSkill's full state dict, and leaves the episode where it was."""
    env = state_env("StackBlocks-v1")
    images, after = {}, {}
    for mode in ("physx", "full"):
        hooked = GraspCorrect(env, CorrectionConfig(route="oracle", compose_goal=False, snapshot=mode, keep_images=True))
        assert hooked.snapshot == mode
        records, _, tcps = run(env, hooked, seed=6, extra_steps=0)
        assert [r["outcome"] for r in records] == ["pending", "corrected"]
        images[mode] = hooked.records[-1].images["pre_grasp"].astype(int)
        after[mode] = tcps[-1][:3, 3]
    assert np.abs(images["physx"] - images["full"]).max() <= 2
    np.testing.assert_allclose(after["physx"], after["full"], atol=2e-3)


def _pushed_while_backed_off(env, hooked, dx: float):
    """Run seed 1 with the cube moved ``dx`` (m, world x) just before the hook's second look."""
    look = hooked._look_again

    def push_then_look(b):
        from mani_skill.utils.structs.pose import Pose

        cube = env.unwrapped.cube
        p = cube.pose.p.clone()
        p[:, 0] += dx
        cube.set_pose(Pose.create_from_pq(p=p, q=cube.pose.q))
        return look(b)

    hooked._look_again = push_then_look
    records, _, tcps = run(env, hooked, seed=1)
    start = next(r for r in records if r["outcome"] == "pending")
    done = next(r for r in records if r["outcome"] == "corrected")
    return start, done, tcps[done["step"] + done["executed_steps"] - 1]


def test_the_correction_follows_an_object_that_moved_before_the_regrasp():
    """Once the hand has backed off, the hook looks again: the cube, pushed 2 cm while the hand was
    up (as a policy's own approach pushes objects), is seen there, and the re-grasp lands on it.
    Pushed out of the hand camera's view, it is not seen, and the correction goes on as planned."""
    env = make_env("PickCube-v1", max_episode_steps=400)
    config = CorrectionConfig(strategy="proposal", compose_goal=False)
    start, done, end = _pushed_while_backed_off(env, GraspCorrect(env, config), 0.02)
    assert done["look_again"]["seen"] and done["look_again"]["followed"], done["look_again"]
    assert done["look_again"]["shift_mm"] == pytest.approx(20.0, abs=2.0)
    moved = np.asarray(done["corrected_tcp"])[:3, 3] - np.asarray(start["corrected_tcp"])[:3, 3]
    np.testing.assert_allclose(moved, [0.02, 0.0, 0.0], atol=0.002)
    assert np.linalg.norm(end[:3, 3] - np.asarray(done["corrected_tcp"])[:3, 3]) < 0.01
    start, done, end = _pushed_while_backed_off(env, GraspCorrect(env, config), 0.5)
    assert done["look_again"] == {"seen": False, "followed": False}
    assert done["corrected_tcp"] == start["corrected_tcp"]
    assert np.linalg.norm(end[:3, 3] - np.asarray(start["corrected_tcp"])[:3, 3]) < 0.01
    env.close()


def test_the_hook_rearms_for_each_grasp_of_a_multi_grasp_task():
    """PlaceCups-v2 with 2 mugs: the noisy expert grasps twice and the hook sees both grasps (one
    record each, grasp 0 then 1, in the evaluation's row); max_corrections=1 would see only the
    first."""
    from ms_graspcorrect.baselines.policies import load_policy
    from ms_graspcorrect.correction.trigger import grasp_limit
    from ms_graspcorrect.evaluation.with_without import run_episode

    env = make_env("PlaceCups-v2", max_episode_steps=600)
    try:
        env.reset(seed=2, options=dict(variation="2"))
        assert grasp_limit(env.unwrapped, None).tolist() == [2] and grasp_limit(env.unwrapped, 1).tolist() == [1]
        hooked = GraspCorrect(env, CorrectionConfig(compose_goal=False, route="oracle"))
        row = run_episode(env, hooked, load_policy("expert", env, "PlaceCups-v2"), seed=2, max_steps=600,
                          options=dict(variation="2"))
        assert [g["grasp"] for g in row["grasps"]] == [0, 1], row
        assert row["grasps"][0]["step"] < row["grasps"][1]["step"]
    finally:
        env.close()


def test_a_kept_grasp_is_one_grasp_moment_even_when_more_are_allowed():
    """The jaws close over several steps after the gate keeps a grasp; the hook must not see a new
    grasp moment at each of them (it re-arms only once the policy commands the jaws open)."""
    env = make_env("StackCube-v1", max_episode_steps=400)
    try:
        hooked = GraspCorrect(env, CorrectionConfig(compose_goal=False, max_corrections=3))
        records, _, _ = run(env, hooked, seed=0, noise=GraspNoise.none())
        final = [r for r in records if r["outcome"] != "pending"]
        assert [(r["grasp"], r["outcome"]) for r in final] == [(0, "kept-policy-grasp")], final
    finally:
        env.close()


def test_a_kept_grasp_leaves_the_episode_exactly_as_the_policy_alone():
    """o_t(g)-W is rendered in a twin env (the shadow), so a grasp the gate keeps is the policy's
    bit for bit: every later TCP pose and the cube's final pose equal the unhooked run's."""
    env = make_env("StackCube-v1")
    try:
        hooked = GraspCorrect(env, CorrectionConfig(compose_goal=False))
        records, _, tcps = run(env, hooked, seed=0, noise=GraspNoise.none())
        final = [r for r in records if r["outcome"] != "pending"]
        assert [r["outcome"] for r in final] == ["kept-policy-grasp"], final
        assert final[0]["pre_frame_from"] == "shadow"
        cube = env.unwrapped.cubeA.pose.raw_pose.clone()
        expert = ScriptedExpert(env, noise=GraspNoise.none())
        env.reset(seed=0)
        expert.reset(0)
        plain = []
        for _ in range(expert.horizon + 30):
            env.step(expert.act())
            plain.append(env.unwrapped.agent.tcp.pose.to_transformation_matrix()[0].cpu().numpy())
        np.testing.assert_array_equal(np.stack(tcps), np.stack(plain))
        assert torch.equal(env.unwrapped.cubeA.pose.raw_pose, cube)
    finally:
        env.close()


def test_the_shadow_renders_the_restored_frame_without_touching_the_env(state_env):
    from ms_graspcorrect.correction.twin_env import TwinEnv, pre_grasp_frame
    from ms_graspcorrect.correction.snapshots import SnapshotRing
    from ms_graspcorrect.grasp_moment import HAND_CAMERA

    env = state_env("StackCups-v2")
    ring = SnapshotRing(env, "physx", 10)
    shadow = TwinEnv(env, HAND_CAMERA, ring.kind)
    expert = ScriptedExpert(env, noise=GraspNoise.none())
    env.reset(seed=4)
    shadow.begin_episode(dict(seed=4))
    expert.reset(4)
    for _ in range(40):
        ring.take()
        env.step(expert.act())
    before = env.unwrapped.scene.px.pack()
    twin, tcp_twin, how = pre_grasp_frame(env, ring, shadow, 0, True)
    assert how == "shadow" and env.unwrapped.scene.px.pack() == before
    own, tcp_own, how = pre_grasp_frame(env, ring, shadow, 0, False)
    assert how == "restore"
    np.testing.assert_array_equal(twin.rgb, own.rgb)
    np.testing.assert_array_equal(twin.segmentation, own.segmentation)
    np.testing.assert_array_equal(tcp_twin, tcp_own)
    shadow.begin_episode(dict(seed=None))  # an unseeded episode cannot be drawn again: rewind instead
    assert not shadow.available and pre_grasp_frame(env, ring, shadow, 0, True)[2] == "restore"
    shadow.close()
