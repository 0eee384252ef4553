"""The expert evaluation writes as it goes, resumes, and refuses a corrupt results file."""

from __future__ import annotations

import json

import pytest

from ms_graspcorrect.evaluation import expert as expert_eval
from ms_graspcorrect.jsonl import read_results


def test_resume_runs_only_missing_episodes(tmp_path):
    first = expert_eval.jobs(["StackCube-v1"], [0.0], range(2))
    rows = expert_eval.run(first, tmp_path, progress=False)
    assert len(rows) == 2
    before = [r["seconds"] for r in rows]
    rows = expert_eval.run(expert_eval.jobs(["StackCube-v1"], [0.0], range(3)), tmp_path, progress=False)
    assert len(rows) == 3 and [r["seconds"] for r in rows[:2]] == before
    summary = expert_eval.summarize(rows)
    assert summary["StackCube-v1"][0.0]["n"] == 3
    assert "| StackCube-v1 |" in expert_eval.markdown_table(summary)


def test_torn_last_line_is_ignored_and_corrupt_middle_line_raises(tmp_path):
    path = tmp_path / "episodes.jsonl"
    good = json.dumps(dict(task="t", noise_scale=0.0, seed=0, success=True, seconds=1.0))
    path.write_text(good + "\n" + '{"task": "t", "noi')
    assert len(read_results(path)) == 1
    path.write_text(good + "\n" + "garbage\n" + good + "\n")
    with pytest.raises(ValueError, match=r"episodes.jsonl: line 2 is not valid JSON"):
        read_results(path)


def test_jobs_cover_every_task_noise_and_seed_once_and_check_the_noise_first():
    all_jobs = expert_eval.jobs(["a", "b"], [0.0, 1.0], range(5))
    assert len({j.key for j in all_jobs}) == len(all_jobs) == 20
    with pytest.raises(ValueError):
        expert_eval.jobs(["a"], [-1.0], range(1))


def test_fresh_scene_rows_are_recorded_and_not_mixed_with_others(tmp_path):
    """Episodes in rebuilt scenes run and say so in their rows; a folder refuses the other kind."""
    jobs = expert_eval.jobs(["StackCube-v1"], [0.0], range(2))
    fresh = expert_eval.run(jobs, tmp_path / "fresh", progress=False, fresh_scene=True)
    assert [r["fresh_scene"] for r in fresh] == [True, True] and all(r["success"] for r in fresh)
    with pytest.raises(ValueError, match="fresh_scene=True; this run has fresh_scene=False"):
        expert_eval.run(jobs, tmp_path / "fresh", progress=False)
    expert_eval.run(jobs[:1], tmp_path / "plain", progress=False)
    with pytest.raises(ValueError, match="fresh_scene=False; this run has fresh_scene=True"):
        expert_eval.run(jobs, tmp_path / "plain", progress=False, fresh_scene=True)
