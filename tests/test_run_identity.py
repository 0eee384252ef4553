"""Run identity of output folders: written once, atomically; a different identity is refused."""

from __future__ import annotations

import hashlib
import json

import pytest

from ms_graspcorrect.run_identity import RunMismatch, file_digest, package_version, write_or_check

IDENT = {"task": "PickCube-v1", "noise": {"position": 0.025, "yaw_deg": 20.0}, "sizes": (64, 64)}


def test_written_once_then_checked(tmp_path):
    rec = write_or_check(tmp_path / "run", IDENT)
    stored = json.loads((tmp_path / "run" / "run.json").read_text())
    assert stored["identity"] == {**IDENT, "sizes": [64, 64]} == rec["identity"]
    assert stored["package_version"] == package_version() != "unknown"
    assert [p.name for p in (tmp_path / "run").iterdir()] == ["run.json"]  # no temporary left
    assert write_or_check(tmp_path / "run", dict(IDENT))["identity"] == stored["identity"]  # same: accepted


def test_mismatch_names_each_field_and_keeps_the_file(tmp_path):
    write_or_check(tmp_path, IDENT)
    before = (tmp_path / "run.json").read_bytes()
    other = {**IDENT, "noise": {"position": 0.01, "yaw_deg": 20.0}, "task": "InsertPeg-v1"}
    with pytest.raises(RunMismatch) as e:
        write_or_check(tmp_path, other)
    msg = str(e.value)
    assert "noise.position: was 0.025, now 0.01" in msg and "task: was 'PickCube-v1', now 'InsertPeg-v1'" in msg
    assert "yaw_deg" not in msg and "--out" in msg and "delete" in msg and "\n" not in msg
    assert [f[0] for f in e.value.fields] == ["noise.position", "task"]
    assert isinstance(e.value, ValueError) and (tmp_path / "run.json").read_bytes() == before


def test_new_fields(tmp_path):
    write_or_check(tmp_path, IDENT)
    with pytest.raises(RunMismatch, match=r"seed: was '<absent>', now 3"):
        write_or_check(tmp_path, {**IDENT, "seed": 3})
    write_or_check(tmp_path, {**IDENT, "seed": 3}, allow_new_fields=True)
    assert json.loads((tmp_path / "run.json").read_text())["identity"]["seed"] == 3
    with pytest.raises(RunMismatch, match=r"seed: was 3, now '<absent>'"):
        write_or_check(tmp_path, IDENT, allow_new_fields=True)  # a field dropped is still a difference


def test_unreadable_identity_is_refused_not_replaced(tmp_path):
    (tmp_path / "other.json").write_text("{torn")
    with pytest.raises(RunMismatch, match="other.json is not a readable run identity"):
        write_or_check(tmp_path, IDENT, name="other.json")
    assert (tmp_path / "other.json").read_text() == "{torn"


def test_file_digest(tmp_path):
    p = tmp_path / "checkpoint.pt"
    p.write_bytes(b"weights" * 1000)
    assert file_digest(p) == hashlib.sha256(b"weights" * 1000).hexdigest()[:16]
    p.write_bytes(b"weights" * 999)
    assert file_digest(p) != hashlib.sha256(b"weights" * 1000).hexdigest()[:16]
