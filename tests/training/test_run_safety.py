"""Output folders of the pair generator and the GCBC trainer are safe against interruption and
silent overwrite: a corrupt chunk is regenerated, a run is never replaced without --overwrite,
and a resume with other settings is refused naming the fields."""

from __future__ import annotations

import json
import re
import shutil

import pytest

from ms_graspcorrect.cli import generate_pairs, train_gcbc
from ms_graspcorrect.run_identity import RunMismatch
from ms_graspcorrect.training import pairs
from ms_graspcorrect.training.trainer import read_checkpoint

from .conftest import TASK


def test_corrupt_chunk_is_regenerated_and_settings_are_checked(pair_root, tmp_path, capsys):
    src = pair_root[0] / TASK
    task_dir = tmp_path / "pairs" / TASK
    task_dir.mkdir(parents=True)
    for name in ("pairs_000000-000000.h5", "pairs_000000-000000.json"):
        shutil.copy(src / name, task_dir / name)
    h5 = task_dir / "pairs_000000-000000.h5"
    data = h5.read_bytes()
    h5.write_bytes(data[: len(data) // 2])  # a chunk cut short (disk full, copy interrupted)
    argv = ["--tasks", TASK, "--pairs", "1", "--chunk-size", "1", "--out", str(tmp_path / "pairs"), "--quiet"]

    with pytest.warns(UserWarning, match="chunk pairs_000000-000000.h5 .*failed its read check"):
        report = generate_pairs.run(argv)[TASK]
    assert report["new_pairs"] + report["new_skipped"] == 1 and report["total_pairs"] + report["total_skipped"] == 1
    assert list(pairs.read_chunk(h5)["seed"]) == pairs.read_sidecar(h5)["seeds"]
    assert (task_dir / "pairs_000000-000000.h5.corrupt").read_bytes() == data[: len(data) // 2]  # kept aside
    assert (task_dir / "pairs_000000-000000.json.corrupt").exists()

    capsys.readouterr()
    report = generate_pairs.run(argv)[TASK]  # nothing left to do
    assert report["new_pairs"] == 0 and report["seconds_per_seed"] is None
    line = capsys.readouterr().out
    assert '"seconds_per_seed": null' in line and "nan" not in line

    before = sorted(p.name for p in task_dir.iterdir())
    with pytest.raises(RunMismatch, match=r"noise_seed: was 0, now 1.*another --out"):
        generate_pairs.run([*argv, "--noise-seed", "1", "--pairs", "2"])
    with pytest.raises(RunMismatch, match=r"noise.yaw_deg: was 20.0, now 5.0"):
        generate_pairs.run([*argv, "--noise-yaw-deg", "5"])
    assert sorted(p.name for p in task_dir.iterdir()) == before
    identity = json.loads((task_dir / "run.json").read_text())["identity"]
    assert identity["noise_seed"] == 0
    assert identity == json.loads((src / "run.json").read_text())["identity"]  # the CLI's env = the fixture's


def test_training_never_replaces_a_run_silently(pair_root, tmp_path, capsys):
    out = tmp_path / "run"
    base = ["--data", str(pair_root[0]), "--out", str(out), "--batch-size", "4", "--warmup-steps", "1",
            "--threads", "1", "--device", "cpu", "--quiet", "--no-evaluate"]
    assert train_gcbc.run([*base, "--steps", "2"])["step"] == 2
    ckpt, log = (out / "checkpoint.pt").read_bytes(), (out / "train_log.jsonl").read_bytes()
    (out / "eval.json").write_text('{"held_out": "of the step-2 run"}')

    def refused(argv, pattern):  # one line on stderr, exit status 2
        with pytest.raises(SystemExit) as e:
            train_gcbc.main(argv)
        err = capsys.readouterr().err.strip()
        assert e.value.code == 2 and len(err.splitlines()) == 1 and re.search(pattern, err), err

    refused([*base, "--steps", "1"], r"already holds a run .*--resume.*--overwrite")
    assert (out / "checkpoint.pt").read_bytes() == ckpt and (out / "train_log.jsonl").read_bytes() == log

    refused([*base, "--steps", "3", "--resume", "--lam", "1.0"], r"config.lam: was 0.2, now 1.0")
    assert (out / "checkpoint.pt").read_bytes() == ckpt

    res = train_gcbc.run([*base, "--steps", "3", "--resume"])  # only steps differ: continues
    assert (res["start_step"], res["step"]) == (2, 3)

    res = train_gcbc.run([*base, "--steps", "1", "--overwrite"])
    assert (res["start_step"], res["step"]) == (0, 1) and read_checkpoint(out / "checkpoint.pt")["step"] == 1
    assert not (out / "eval.json").exists()
    assert [json.loads(x)["step"] for x in (out / "train_log.jsonl").read_text().splitlines()] == [1]
    refused([*base, "--resume", "--overwrite"], "exclude each other")


def test_a_signal_mid_training_keeps_its_step_and_a_resume_keeps_the_log(pair_root, tmp_path, monkeypatch):
    """SIGINT 200 steps in: the loop stops at the end of its step with a checkpoint there (nothing
    lost), ``--resume`` continues from it and the log keeps every earlier row; meanwhile a
    checkpoint is also written every CHECKPOINT_SECONDS (a kill loses at most that)."""
    import os
    import signal
    import threading
    import time

    from ms_graspcorrect.training import trainer
    from ms_graspcorrect.training.data import PairDataset

    from .conftest import tiny_config

    data = PairDataset.load([pair_root[0]], image_size=32)
    out = tmp_path / "run"
    cfg = tiny_config(steps=2000, batch_size=4, log_every=5, checkpoint_every=100000)
    monkeypatch.setattr(trainer, "CHECKPOINT_SECONDS", 0.5)
    seen_time_checkpoint = []

    def interrupt_at_200():
        log = out / "train_log.jsonl"
        while True:
            time.sleep(0.01)
            rows = [json.loads(x) for x in log.read_text().splitlines()] if log.exists() else []
            if not seen_time_checkpoint and (out / "checkpoint.pt").exists():
                seen_time_checkpoint.append(True)
            if rows and rows[-1]["step"] >= 200:
                os.kill(os.getpid(), signal.SIGINT)
                return

    watcher = threading.Thread(target=interrupt_at_200, daemon=True)
    watcher.start()
    with pytest.raises(trainer.TrainingInterrupted) as e:
        trainer.train(cfg, data, out, device="cpu", progress=False)
    watcher.join(5)
    assert e.value.signal_name == "SIGINT" and 200 <= e.value.step < 2000
    assert read_checkpoint(out / "checkpoint.pt")["step"] == e.value.step  # saved where it stopped
    assert seen_time_checkpoint  # written on time before the signal, though checkpoint_every is 100000
    before = (out / "train_log.jsonl").read_text().splitlines()
    res = trainer.train(tiny_config(steps=e.value.step + 10, batch_size=4, log_every=5, checkpoint_every=100000),
                        data, out, resume=True, device="cpu", progress=False)
    assert (res["start_step"], res["step"]) == (e.value.step, e.value.step + 10)
    after = (out / "train_log.jsonl").read_text().splitlines()
    assert after[:len(before)] == before and json.loads(after[len(before)]) == dict(step=e.value.step, resumed=True)
    with pytest.warns(UserWarning, match="nothing to resume"):
        trainer.train(tiny_config(steps=1, batch_size=4), data, tmp_path / "fresh", resume=True, device="cpu", progress=False)
