"""Fitting a grasp prior from demonstrations in ManiSkill's trajectory format (real files)."""

from __future__ import annotations

import json

from ms_graspcorrect.cli import fit_prior as cli
from ms_graspcorrect.correction.grasp_prior import GraspPrior, ObjectFrame, grasp_features, packaged_prior, resolve_prior
from ms_graspcorrect.correction.demonstrations import trajectory_grasps
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.tasks import TASK_IDS
from ms_graspcorrect.envs import STOCK_TASK_IDS


def test_fit_prior_from_recorded_maniskill_trajectories(tmp_path):
    """The command records two clean expert episodes with ManiSkill's RecordEpisode (an .h5 and
    its .json), reads each one's grasp moment back from the env states, and writes a prior that
    accepts the demonstrations' own grasps; the same file fits again through --trajectories."""
    priors = cli.run(["--tasks", "PickCube-v1", "--episodes", "2", "--out", str(tmp_path), "--quiet"])
    h5 = tmp_path / "demonstrations" / "PickCube-v1.h5"
    meta = json.loads(h5.with_suffix(".json").read_text())
    assert meta["env_info"]["env_id"] == "PickCube-v1" and len(meta["episodes"]) == 2
    prior = GraspPrior.load(tmp_path / "PickCube-v1.json")
    assert prior == priors["PickCube-v1"] and prior.samples == 2
    env = make_env("PickCube-v1")
    grasps = trajectory_grasps(h5, env)
    env.close()
    assert [g[2]["episode_id"] for g in grasps] == [0, 1]
    for model, tcp, _ in grasps:
        frame = ObjectFrame.from_model(model)
        assert prior.accepts(grasp_features(frame, model, tcp[None]), frame, model.complete)[0]
    again = cli.run(["--tasks", "PickCube-v1", "--trajectories", str(h5), "--out", str(tmp_path / "again"), "--quiet"])
    assert again["PickCube-v1"].across == prior.across


def test_every_task_ships_a_prior_and_bad_specs_are_named(tmp_path):
    for task in TASK_IDS + STOCK_TASK_IDS:
        assert packaged_prior(task) is not None, task
    assert resolve_prior("auto", "NoSuchTask-v1") is None and resolve_prior(None, "PickCube-v1") is None
    try:
        resolve_prior(str(tmp_path / "missing.json"), "PickCube-v1")
    except FileNotFoundError as e:
        assert "fit one with ms-graspcorrect-fit-prior" in str(e)
    else:
        raise AssertionError("a missing prior file was accepted")
