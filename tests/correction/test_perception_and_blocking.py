"""The perception-only trigger and target, and the blocking (transparent) hook, in the simulator."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from mani_skill.utils.structs.actor import Actor

from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.correction import CorrectionConfig, GraspCorrect
from tests.conftest import ALL_TASKS


@pytest.mark.parametrize("task", ALL_TASKS)
def test_perception_trigger_fires_at_the_experts_grasp_step(state_env, task):
    """Jaws closing around a movable object seen between them by the hand camera: the first
    grasp moment is the step at which the expert closes its jaws, on every task."""
    env = state_env(task)
    hooked = GraspCorrect(env, CorrectionConfig(route="oracle", compose_goal=False))
    expert = ScriptedExpert(env, noise=GraspNoise.none())
    hooked.reset(seed=7)
    expert.reset(7)
    fired = []
    for t in range(expert.grasp_step + 3):
        _, _, _, _, info = hooked.step(expert.act())
        fired += [(t, r["target"]) for r in info.get("graspcorrect", [])]
        if fired:
            break
    assert fired and fired[0][0] == expert.grasp_step, (fired, expert.grasp_step)


class _PoseGuard:
    """Makes every actor's pose (and state) in ``env``'s scene raise while active: ground truth is
    off limits. (The hook's twin env, which renders o_t(g)-W, resets and renders its own scene.)"""

    def __init__(self, monkeypatch, env):
        self.active = False
        guard, scene = self, env.unwrapped.scene

        def pose(actor):
            if guard.active and actor.scene is scene:
                raise AssertionError(f"read the pose of actor {actor.name!r}")
            return _POSE.fget(actor)

        def get_state(actor):
            if guard.active and actor.scene is scene:
                raise AssertionError(f"read the state of actor {actor.name!r}")
            return _GET_STATE(actor)

        monkeypatch.setattr(Actor, "pose", property(pose, _POSE.fset))
        monkeypatch.setattr(Actor, "get_state", get_state)


_POSE, _GET_STATE = Actor.pose, Actor.get_state


class GuardedHook(GraspCorrect):
    """The hook with actor poses forbidden inside its trigger and its correction."""

    guard: _PoseGuard

    def _start(self, *args, **kwargs):
        self.guard.active = True
        try:
            return super()._start(*args, **kwargs)
        finally:
            self.guard.active = False


def test_trigger_and_correction_read_no_object_pose(state_env, monkeypatch):
    """With every actor's pose getter raising during the trigger and the correction, a stock
    task's bad grasp is still found and corrected (the detection, goal and action stages see only
    the hand camera, the TCP and the joints)."""
    env = state_env("StackCube-v1")
    guard = _PoseGuard(monkeypatch, env)
    hooked = GuardedHook(env, CorrectionConfig(grasp_prior=None, compose_goal=True))
    hooked.guard = guard
    original = hooked.trigger.between_jaws
    hooked.trigger.between_jaws = lambda env_, frame, b: _guarded(guard, original, env_, frame, b)
    expert = ScriptedExpert(env, noise=GraspNoise())
    hooked.reset(seed=1)
    expert.reset(1)
    records = []
    for _ in range(expert.horizon):
        _, _, _, _, info = hooked.step(expert.act())
        records += info.get("graspcorrect", [])
    final = [r for r in records if r["outcome"] != "pending"]
    assert len(final) == 1 and final[0]["outcome"] == "corrected", records
    assert final[0]["target"] == "cubeA" and "raise" not in final[0]["reason"]


def _guarded(guard, fn, *args):
    guard.active = True
    try:
        return fn(*args)
    finally:
        guard.active = False


def _episode(env, hooked, seed, blocking):
    expert = ScriptedExpert(env, noise=GraspNoise())
    obs, _ = hooked.reset(seed=seed)
    expert.reset(seed)
    records, info, substeps, acts = [], {}, 0, 0
    while acts < expert.horizon + 10:  # the same number of the policy's steps in both loops
        if blocking or not hooked.correcting.any():
            action = expert.act()  # the waiting loop does not step the policy while the hook corrects
            acts += 1
        obs, _, _, _, info = hooked.step(action)
        records += info.get("graspcorrect", [])
        substeps += int(info.get("graspcorrect_substeps", 0))
    tcp = env.unwrapped.agent.tcp.pose.p[0].cpu().numpy()
    return records, bool(info["success"][0]), tcp, substeps


def test_blocking_mode_gives_the_waiting_loops_outcome(state_env):
    """The same corrected episode, once with the policy waiting while the hook drives the arm and
    once with the whole correction inside the triggering step() (``blocking``): the same record,
    the same outcome, the same end pose; the blocking step reports its sub-steps."""
    env = state_env("StackCube-v1")
    waiting = _episode(env, GraspCorrect(env, CorrectionConfig(compose_goal=False)), seed=1, blocking=False)
    blocking = _episode(env, GraspCorrect(env, CorrectionConfig(compose_goal=False, blocking=True)), seed=1, blocking=True)
    done_w = [r for r in waiting[0] if r["outcome"] == "corrected"]
    done_b = [r for r in blocking[0] if r["outcome"] == "corrected"]
    assert len(done_w) == len(done_b) == 1
    np.testing.assert_allclose(done_w[0]["corrected_tcp"], done_b[0]["corrected_tcp"], atol=1e-3)
    assert blocking[3] == done_b[0]["executed_steps"] and waiting[3] == 0
    assert waiting[1] == blocking[1]
    np.testing.assert_allclose(waiting[2], blocking[2], atol=3e-3)


def test_record_episode_inside_the_blocking_hook_records_what_was_executed(tmp_path):
    """``GraspCorrect(RecordEpisode(env), blocking=True)``: ManiSkill's recorder sees every env
    step with the action actually sent, the hook's included, so replaying the recorded actions
    in a fresh env ends as the live run did, and so does ManiSkill's replay tool run as
    documented (``python -m ms_graspcorrect.maniskill replay_trajectory``), whose replayed
    trajectory has the recorded poses."""
    import h5py
    from mani_skill.utils.wrappers.record import RecordEpisode

    from ms_graspcorrect.envs import make_env

    env = make_env("StackCube-v1", max_episode_steps=200)
    recorder = RecordEpisode(env, str(tmp_path), trajectory_name="traj", save_video=False, save_on_reset=False)
    hooked = GraspCorrect(recorder, CorrectionConfig(compose_goal=False, blocking=True))
    expert = ScriptedExpert(env, noise=GraspNoise())
    hooked.reset(seed=1)
    expert.reset(1)
    records, steps, info = [], 0, {}
    for _ in range(expert.horizon + 10):
        _, _, _, _, info = hooked.step(expert.act())
        records += info.get("graspcorrect", [])
        steps += int(info.get("graspcorrect_substeps", 1))
    live = bool(info["success"][0])
    recorder.flush_trajectory()
    recorder.close()
    assert any(r["outcome"] == "corrected" for r in records)
    with h5py.File(tmp_path / "traj.h5") as f:
        actions = f["traj_0"]["actions"][:]
    assert len(actions) == steps  # every sub-step, not one per call
    replay = make_env("StackCube-v1", max_episode_steps=200)
    replay.reset(seed=1)
    for a in actions:
        _, _, _, _, rinfo = replay.step(a[None])
    assert bool(rinfo["success"][0]) == live
    replay.close()
    done = subprocess.run([sys.executable, "-m", "ms_graspcorrect.maniskill", "replay_trajectory",
                           "--traj-path", str(tmp_path / "traj.h5"), "--save-traj"],
                          env=dict(os.environ, OMP_NUM_THREADS="1"), capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"Replayed 1 episodes, {int(live)}/1" in done.stdout, done.stdout[-2000:]
    if live:  # saved only when it succeeded
        # Poses only, to 0.1 mm: the hook's pre-frame render unpacks PhysX states at the grasp
        # moment, which is not bit-transparent (even unpacking the state just packed changes the
        # next steps), so resting contacts' velocities differ from the replay's by solver noise.
        with h5py.File(tmp_path / "traj.h5") as f, h5py.File(tmp_path / "traj.state.pd_joint_pos.physx_cpu.h5") as g:
            for name in ("actors", "articulations"):
                for k in f["traj_0"]["env_states"][name]:
                    x = f["traj_0"]["env_states"][name][k][:]
                    n = 7 if name == "actors" else 13 + (x.shape[1] - 13) // 2  # root pose [and vel], qpos
                    np.testing.assert_allclose(g["traj_0"]["env_states"][name][k][:, :n], x[:, :n], atol=1e-4, err_msg=k)


def test_record_episode_around_the_hook_is_refused_and_the_helper_builds_the_working_order(state_env, tmp_path):
    """``RecordEpisode(GraspCorrect(env))`` (directly or with wrappers between) would record the
    policy's ignored actions: the hook's ``reset`` refuses it, naming the working order;
    ``record_episode`` builds that order, which resets."""
    import gymnasium as gym
    from mani_skill.utils.wrappers.record import RecordEpisode

    from ms_graspcorrect.maniskill import record_episode

    env = state_env("StackCube-v1")
    hooked = GraspCorrect(env, CorrectionConfig(compose_goal=False, blocking=True))
    for outer in (RecordEpisode(hooked, str(tmp_path), save_trajectory=False, save_video=False),
                  RecordEpisode(gym.Wrapper(hooked), str(tmp_path), save_trajectory=False, save_video=False)):
        with pytest.raises(ValueError, match=r"inside the hook: GraspCorrect\(RecordEpisode\(env"):
            outer.reset(seed=0)
    working = record_episode(env, str(tmp_path), CorrectionConfig(compose_goal=False, blocking=True),
                             save_trajectory=False, save_video=False)
    assert isinstance(working, GraspCorrect) and isinstance(working.env, RecordEpisode)
    working.reset(seed=0)


def test_the_record_history_is_bounded(state_env):
    """``records`` keeps the latest ``max_records`` corrections (a bounded deque), the default 100:
    three episodes whose grasp the hook handles, with a cap of two, keep the last two."""
    assert CorrectionConfig().max_records == 100
    env = state_env("StackBlocks-v1")
    hooked = GraspCorrect(env, CorrectionConfig(compose_goal=False, blocking=True, max_records=2))
    outcomes = []
    for seed in (0, 1, 4):  # seeds whose noisy grasp the hook corrects (one record each, whatever the verdict)
        expert = ScriptedExpert(env, noise=GraspNoise())
        hooked.reset(seed=seed)
        expert.reset(seed)
        for _ in range(expert.grasp_step + 2):  # the blocking step that triggers runs the whole re-grasp
            _, _, _, _, info = hooked.step(expert.act())
            outcomes += [r["outcome"] for r in info.get("graspcorrect", []) if r["outcome"] != "pending"]
    assert len(outcomes) == 3, outcomes
    assert hooked.records.maxlen == 2 and [r.episode for r in hooked.records] == [1, 2]


def test_on_a_repaired_frame_the_trigger_sees_an_object_by_the_pads_edge(state_env):
    """A cube 7.5 mm past the side of the pads: outside the exact trigger's box (6 mm), inside a
    repaired frame's (9 mm), whose noisy mask and depth lose the object's outermost pixels (a shape
    beside the pads, SortShape-v2 seed 2006, left 0-4 px of the noisy box where the exact one had
    10-13)."""
    from dataclasses import replace

    from mani_skill.utils.structs.pose import Pose

    from ms_graspcorrect.cameras import capture
    from ms_graspcorrect.correction.trigger import GraspTrigger
    from ms_graspcorrect.grasp_moment import HAND_CAMERA

    env = state_env("StackCube-v1")
    env.reset(seed=0)
    u = env.unwrapped
    tcp = u.agent.tcp.pose.to_transformation_matrix()[0].cpu().numpy()
    trigger = GraspTrigger()
    c, half = trigger.config, 0.02
    x_dir = tcp[:3, 0] / np.linalg.norm(tcp[:3, 0])
    yaw = np.arctan2(x_dir[1], x_dir[0])
    p = tcp[:3, 3] + x_dir * (c.pad_half_width + 0.0075 + half) - np.array([0, 0, 0.004 + half])
    q = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    u.cubeA.set_pose(Pose.create_from_pq(torch.tensor([p], dtype=torch.float32), torch.tensor([q], dtype=torch.float32)))
    u.cubeB.set_pose(Pose.create_from_pq(torch.tensor([[0.3, 0.3, 0.02]]), torch.tensor([[1.0, 0, 0, 0]])))
    frame = capture(env, [HAND_CAMERA])[HAND_CAMERA]
    cube = int(u.cubeA.per_scene_id[0])
    assert (frame.segmentation[0] == cube).sum() > 200  # in view
    assert cube not in trigger.between_jaws(env, frame, 0)
    repaired = replace(frame, measured=frame.depth > 0)
    assert trigger.between_jaws(env, repaired, 0).get(cube, 0) >= c.min_pixels
