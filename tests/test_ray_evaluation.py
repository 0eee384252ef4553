"""Evaluation on a local Ray of 2 workers: the same per-seed outcomes as the serial path, and a
worker killed by its pid mid-run leaves no duplicate and no lost row. Runs only where the extra
``ms-graspcorrect[ray]`` is installed (CI installs it)."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import psutil
import pytest

ray = pytest.importorskip("ray")

from ms_graspcorrect.evaluation import correction as correction_eval  # noqa: E402

TASKS, CONDITIONS = ["PickCube-v1", "StackCube-v1"], ["without", "with"]


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def outcomes(rows):
    return {(r["task"], r["condition"], r["seed"]): (r["success"], r.get("outcome")) for r in rows}


def test_ray_gives_the_serial_outcomes_per_seed(local_ray, tmp_path):
    kw = dict(seed_sets=1, episodes=2, progress=False, fresh_scene=True)
    serial = correction_eval.evaluate(TASKS, ["expert"], CONDITIONS, tmp_path / "serial", **kw)
    on_ray = correction_eval.evaluate(TASKS, ["expert"], CONDITIONS, tmp_path / "ray", ray=dict(workers=2), **kw)
    assert len(serial) == len(on_ray) == 8
    # With fresh scenes an episode is a function of its seed: no flips were seen here, and a flip
    # would be PhysX non-determinism between processes (docs/ray.md).
    assert outcomes(on_ray) == outcomes(serial)
    # The same run identity: the folders' rows are interchangeable, and a rerun resumes (nothing new).
    assert {r["run"] for r in on_ray} == {r["run"] for r in serial}
    again = correction_eval.evaluate(TASKS, ["expert"], CONDITIONS, tmp_path / "ray", ray=dict(workers=2), **kw)
    assert len((tmp_path / "ray" / "episodes.jsonl").read_text().splitlines()) == 8 and len(again) == 8


def _ray_worker_pids() -> list[int]:
    """This test's Ray workers: processes under this one (the local Ray it started) whose title
    Ray set to the actor's class."""
    pids = []
    for p in psutil.Process().children(recursive=True):
        try:
            if "ray::_Worker" in " ".join(p.cmdline()):
                pids.append(p.pid)
        except psutil.Error:
            pass
    return pids


def test_a_worker_killed_mid_run_loses_no_row_and_duplicates_none(local_ray, tmp_path):
    out = tmp_path / "killed"
    killed: list[int] = []

    def kill_after_first_row():
        path = out / "episodes.jsonl"
        deadline = time.time() + 600
        while time.time() < deadline:
            rows_now = len(path.read_text().splitlines()) if path.is_file() else 0
            if rows_now:
                pids = _ray_worker_pids()
                if pids:
                    os.kill(pids[0], signal.SIGKILL)
                    killed.append((pids[0], rows_now))
                    return
            time.sleep(0.2)

    killer = threading.Thread(target=kill_after_first_row, daemon=True)
    killer.start()
    rows = correction_eval.evaluate(TASKS, ["expert"], CONDITIONS, out, seed_sets=1, episodes=3, progress=False,
                                    fresh_scene=True, ray=dict(workers=2))
    killer.join(timeout=10)
    assert killed and killed[0][1] < 12, "no worker was killed mid-run"
    lines = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    keys = [(r["task"], r["condition"], r["seed_set"], r["episode"]) for r in lines]
    assert len(keys) == len(set(keys)) == 12 and len(rows) == 12
    assert set(keys) == {(t, c, 0, i) for t in TASKS for c in CONDITIONS for i in range(3)}
