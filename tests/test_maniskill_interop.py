"""ManiSkill's own tools on this package's tasks, through ``python -m ms_graspcorrect.maniskill``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from mani_skill.utils.wrappers.record import RecordEpisode

from ms_graspcorrect.envs import make_env
from ms_graspcorrect.maniskill import main, resolve_tool

ROOT = Path(__file__).resolve().parents[1]


def maniskill_tool(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    """``python -m ms_graspcorrect.maniskill ARGS...`` in a fresh process (the documented command)."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "ms_graspcorrect.maniskill", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def assert_same_group(a: h5py.Group, b: h5py.Group, path: str = "") -> None:
    assert set(a) == set(b), (path, sorted(a), sorted(b))
    for k in a:
        if isinstance(a[k], h5py.Group):
            assert_same_group(a[k], b[k], f"{path}/{k}")
        else:
            np.testing.assert_allclose(a[k][:], b[k][:], atol=1e-6, err_msg=f"{path}/{k}")


@pytest.fixture(scope="module")
def random_trajectory(tmp_path_factory) -> Path:
    """Two short episodes of random joint targets on StackBlocks-v1 (state obs, no video)."""
    out = tmp_path_factory.mktemp("traj")
    env = make_env("StackBlocks-v1")
    recorder = RecordEpisode(env, str(out), trajectory_name="traj", save_video=False, save_on_reset=False)
    for seed in (3, 4):
        recorder.reset(seed=seed)
        recorder.action_space.seed(seed)
        for _ in range(15):
            recorder.step(recorder.action_space.sample())
        recorder.flush_trajectory()
    recorder.close()
    return out / "traj.h5"


@pytest.mark.parametrize("procs", [1, 2])
def test_replay_trajectory_replays_a_package_task(random_trajectory, tmp_path, procs):
    """``python -m ms_graspcorrect.maniskill replay_trajectory`` replays a StackBlocks-v1 trajectory
    (which plain ``python -m mani_skill.trajectory.replay_trajectory`` refuses with NameNotFound):
    the replayed file has the recorded actions and the same env states at every step, in one
    process and with ``-n 2`` (processes spawned by the tool, which must know the task too)."""
    traj = tmp_path / "traj.h5"
    traj.write_bytes(random_trajectory.read_bytes())
    traj.with_suffix(".json").write_text(random_trajectory.with_suffix(".json").read_text())
    done = maniskill_tool("replay_trajectory", "--traj-path", str(traj), "--save-traj", "--allow-failure",
                          "-n", str(procs))
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Replayed 2 episodes, 2/2" in done.stdout, done.stdout[-2000:]
    replayed = tmp_path / "traj.state.pd_joint_pos.physx_cpu.h5"
    assert replayed.exists(), sorted(p.name for p in tmp_path.iterdir())
    with h5py.File(traj) as original, h5py.File(replayed) as again:
        assert set(original) == set(again) == {"traj_0", "traj_1"}
        for k in original:
            np.testing.assert_array_equal(original[k]["actions"][:], again[k]["actions"][:])
            assert_same_group(original[k]["env_states"], again[k]["env_states"], k)


def test_demo_random_action_runs_a_package_task():
    done = maniskill_tool("demo_random_action", "-e", "StackBlocks-v1", "--render-mode", "none", "--quiet", "-s", "0")
    assert done.returncode == 0, done.stderr[-3000:]


def test_tool_names_and_usage(capsys):
    assert resolve_tool("replay_trajectory") == "mani_skill.trajectory.replay_trajectory"
    assert resolve_tool("demo_random_action") == "mani_skill.examples.demo_random_action"
    assert resolve_tool("mani_skill.trajectory.merge_trajectory") == "mani_skill.trajectory.merge_trajectory"
    with pytest.raises(SystemExit, match="no ManiSkill tool module 'no_such_tool'"):
        resolve_tool("no_such_tool")
    with pytest.raises(SystemExit) as e:
        main([])
    assert e.value.code == 2 and "usage: python -m ms_graspcorrect.maniskill TOOL" in capsys.readouterr().out
