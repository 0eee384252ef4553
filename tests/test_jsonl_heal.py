"""JSONL results files heal a torn last line (a killed run) before the next row is appended."""

from __future__ import annotations

import json
import warnings

import pytest

from ms_graspcorrect.detection.vlm import RecordingVLM, ReplayVLM, query_key
from ms_graspcorrect.jsonl import append_row, heal, open_append, read_results

ROWS = [{"task": "PickCube-v1", "seed": s, "success": s % 2 == 0} for s in range(3)]
FRAGMENT = '{"task": "PickCube-v1", "seed": 3, "succ'  # the row a killed run was writing


def _write(path, rows, tail=""):
    with open_append(path) as f:
        for r in rows:
            append_row(f, r)
    with path.open("a") as f:
        f.write(tail)


def test_torn_last_line_is_cut_before_the_next_row(tmp_path):
    path = tmp_path / "episodes.jsonl"
    _write(path, ROWS, FRAGMENT)
    with pytest.warns(UserWarning, match=rf"episodes.jsonl: dropped a torn last line \({len(FRAGMENT)} bytes"):
        with open_append(path) as f:
            append_row(f, {"task": "PickCube-v1", "seed": 3, "success": True})
    assert read_results(path) == ROWS + [{"task": "PickCube-v1", "seed": 3, "success": True}]
    assert path.read_text().count("\n") == 4
    assert (tmp_path / "episodes.jsonl.torn").read_text() == FRAGMENT + "\n"  # the dropped bytes are kept
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert heal(path) == 0  # a sound file is left alone, silently


def test_heal_cases(tmp_path):
    path = tmp_path / "r.jsonl"
    assert heal(path) == 0 and not path.exists()
    path.write_text("")
    assert heal(path) == 0
    _write(path, ROWS, json.dumps({"seed": 9}))  # a complete row that only lacks its newline is kept
    assert heal(path) == 0 and path.read_text().endswith('{"seed": 9}\n')
    with path.open("a") as f:
        f.write('{"seed": 10, "x"\n')  # a newline-terminated line that is not JSON is torn too
    with pytest.warns(UserWarning, match="17 bytes"):
        assert heal(path) == 17
    assert read_results(path) == ROWS + [{"seed": 9}]
    big = tmp_path / "big.jsonl"  # lines longer than heal's read block
    _write(big, [{"blob": "x" * 200_000}], '{"blob": "' + "y" * 150_000)
    with pytest.warns(UserWarning):
        assert heal(big) == 150_010
    assert read_results(big) == [{"blob": "x" * 200_000}]


def test_vlm_recording_after_a_killed_run_replays(tmp_path):
    """A real writer of the package (RecordingVLM) appending to a file a killed run left torn."""
    answers = tmp_path / "answers.jsonl"
    prompts = ["which object?", "is the grasp stable?"]
    with answers.open("w") as f:
        for p in prompts:
            f.write(json.dumps(dict(key=query_key(p, []), text=f"answer to {p}", error=None)) + "\n")
    rec_path = tmp_path / "recording.jsonl"
    RecordingVLM(ReplayVLM(answers), rec_path).ask(prompts[0])
    with rec_path.open("a") as f:
        f.write('{"key": "abc", "backend": "repl')
    with pytest.warns(UserWarning, match="recording.jsonl"):
        reply = RecordingVLM(ReplayVLM(answers), rec_path).ask(prompts[1])
    assert reply.text == "answer to is the grasp stable?"
    assert [r["prompt"] for r in read_results(rec_path)] == prompts
    replay = ReplayVLM(rec_path)  # refuses any line that is not a row
    assert replay.ask(prompts[1]).text == reply.text
