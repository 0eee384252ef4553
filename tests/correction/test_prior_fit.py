"""Fitting a grasp prior from demonstrations in ManiSkill's trajectory format (real files)."""

from __future__ import annotations

import json

import pytest

from ms_graspcorrect.cli import fit_prior as cli
from ms_graspcorrect.correction.grasp_prior import GraspPrior, ObjectFrame, grasp_features, packaged_prior, resolve_prior
from ms_graspcorrect.correction.trajectory_grasps import trajectory_grasps
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.tasks import TASK_IDS, V2_TASK_IDS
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
    for task in TASK_IDS + V2_TASK_IDS:  # the objects' sizes, read under imperfect sensing (GraspPrior.sized)
        sizes = packaged_prior(task).sizes
        assert sizes and all(10.0 <= v <= 100.0 for v in sizes.values()), (task, sizes)
    assert resolve_prior("auto", "NoSuchTask-v1") is None and resolve_prior(None, "PickCube-v1") is None
    try:
        resolve_prior(str(tmp_path / "missing.json"), "PickCube-v1")
    except FileNotFoundError as e:
        assert "fit one with ms-graspcorrect-fit-prior" in str(e)
    else:
        raise AssertionError("a missing prior file was accepted")


@pytest.mark.slow  # 45 s: labelled attempts of a user policy, a fit, an evaluation with the fitted prior
def test_a_user_policy_s_labelled_attempts_give_a_prior_with_a_success_model_the_evaluation_uses(tmp_path, capsys):
    """``fit-prior --policy module:factory --outcomes`` records the user's policy (failures kept),
    fits the prior on its successes and a success model on its attempts; ``evaluate --grasp-prior``
    then runs the hook on that prior (its digest in the run's identity); a folder without the
    task's prior is named before any episode."""
    import pytest

    from ms_graspcorrect.cli import evaluate_correction

    out = tmp_path / "priors"
    task = "PegInsertionSide-v1"
    priors = cli.run(["--tasks", task, "--policy", "tests.correction.policy_factory:noisy_solution",
                      "--episodes", "10", "--first-seed", "120000", "--outcomes", "--out", str(out), "--quiet"])
    prior = priors[task]
    meta = json.loads((out / "demonstrations" / f"{task}.json").read_text())
    wins = sum(e["success"] for e in meta["episodes"])
    assert len(meta["episodes"]) == 10 and 0 < wins < 10  # failures kept
    model = prior.success_model
    assert model is not None and model.attempts <= 10 and prior.samples == wins
    assert "noisy_solution" in prior.source and prior.tolerance_from.startswith("spread, with a success model")
    assert GraspPrior.load(out / f"{task}.json").success == prior.success
    evaluate_correction.run(["--tasks", task, "--policies", "solution-high", "--conditions", "with",
                             "--seed-sets", "1", "--episodes", "1", "--grasp-prior", str(out), "--out", str(tmp_path / "e"),
                             "--quiet"])
    idents = [json.loads(p.read_text()) for p in (tmp_path / "e" / "runs").glob("*.json")]
    assert any(i["hook"]["grasp_prior"] is not None and i["hook"]["grasp_prior"] != _packaged_digest(task)
               for i in idents)
    with pytest.raises(SystemExit):
        evaluate_correction.main(["--tasks", "StackCube-v1", "--conditions", "with", "--grasp-prior", str(out),
                                  "--out", str(tmp_path / "f"), "--quiet"])
    assert "no grasp prior for StackCube-v1" in capsys.readouterr().err
    assert not (tmp_path / "f" / "episodes.jsonl").exists() or not (tmp_path / "f" / "episodes.jsonl").read_text()


def _packaged_digest(task: str) -> str:
    from dataclasses import asdict

    from ms_graspcorrect.run_identity import bytes_digest

    return bytes_digest(json.dumps(asdict(packaged_prior(task)), sort_keys=True).encode())


def test_bad_fit_prior_inputs_are_named_before_any_episode(tmp_path, capsys):
    import pytest

    empty = tmp_path / "empty.h5"
    empty.write_bytes(b"")
    empty.with_suffix(".json").write_text("{}")
    cases = [(["--trajectories", str(empty)], "is empty"),
             (["--episodes", "0"], "--episodes must be at least 1"),
             (["--first-seed", "-1"], "--first-seed"),
             (["--policy", "no_such_module:make"], "cannot load policy factory")]
    for argv, msg in cases:
        with pytest.raises(SystemExit) as e:
            cli.main(["--tasks", "PickCube-v1", "--out", str(tmp_path / "out"), "--quiet"] + argv)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip()
        assert msg in err and len(err.splitlines()) == 1, err
        assert not (tmp_path / "out").exists()
