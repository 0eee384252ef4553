"""Pair files: interrupted, resumed and extended generation; the stored fields; clear errors."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest

from ms_graspcorrect.training import pairs
from ms_graspcorrect.training.data import PairDataset

from .conftest import TASK


def test_interrupted_generation_has_every_seed_once(pair_root):
    root, log = pair_root
    assert (log["interrupted"].pairs, log["resumed"].pairs, log["extended"].pairs, log["rerun"].pairs) == (1, 1, 2, 0)
    task_dir = root / TASK
    stored = []
    for h5 in pairs.chunk_paths(task_dir):
        stored += pairs.read_sidecar(h5)["seeds"]
        assert list(pairs.read_chunk(h5)["seed"]) == pairs.read_sidecar(h5)["seeds"]
    assert sorted(stored) == [0, 1, 2, 3]
    assert not list(task_dir.glob(".*tmp"))
    ds = PairDataset.load(root)
    assert sorted(ds.seeds.tolist()) == [0, 1, 2, 3]


def test_pair_fields_for_goal_stage(pair_root):
    root, _ = pair_root
    h5 = pairs.chunk_paths(root / TASK)[0]
    d = pairs.read_chunk(h5)
    n = len(d["seed"])
    for prefix in ("noisy", "noisy/pre", "clean"):
        assert d[f"{prefix}/rgb"].shape[1:] == (128, 128, 3) and d[f"{prefix}/rgb"].dtype == np.uint8
        assert d[f"{prefix}/depth"].dtype == np.float32 and d[f"{prefix}/segmentation"].dtype == np.int32
        assert d[f"{prefix}/intrinsic"].shape == (n, 3, 3) and d[f"{prefix}/extrinsic"].shape == (n, 3, 4)
    assert d["clean/contacts"].shape == (n, 2, 3) and d["noisy/tcp_world"].shape == (n, 4, 4)
    assert d["noisy/qpos"].shape == (n, 9) and d["noisy/action"].shape == (n, 8)
    assert d["robot_segmentation_ids"].ndim == 1 and d["target_segmentation_id"].shape == (n,)
    # the target object is visible in the clean grasp view, and the noisy grasp differs from the clean one
    assert (d["clean/segmentation"] == d["target_segmentation_id"][:, None, None]).any()
    assert np.abs(d["noisy/action"][:, :3] - d["clean/action"][:, :3]).max() > 1e-3
    side = pairs.read_sidecar(h5)
    assert side["noise"] == {"position": 0.025, "yaw_deg": 20.0, "tilt_deg": 0.0} and side["noise_seed"] == 0
    assert "noisy/pre/*" in side["fields"] and side["versions"]["mani_skill"]


def test_stock_task_pair_names_its_target(tmp_path):
    """A stock task has no target id of its own: the spec's actor (the peg) is the target."""
    from ms_graspcorrect.correction import STOCK_DESCRIPTIONS

    st = pairs.generate("PegInsertionSide-v1", tmp_path, [0], chunk_size=1, progress=False)
    assert st.pairs == 1
    d = pairs.read_chunk(pairs.chunk_paths(tmp_path / "PegInsertionSide-v1")[0])
    target = int(d["target_segmentation_id"][0])
    assert target not in d["robot_segmentation_ids"]
    seg = d["clean/segmentation"][0]
    assert (seg == target).mean() > 0.01  # the peg fills part of the clean grasp view
    assert d["task_description"][0].decode() == STOCK_DESCRIPTIONS["PegInsertionSide-v1"]


def test_other_noise_is_refused(pair_root):
    from ms_graspcorrect.baselines import GraspNoise

    root, _ = pair_root
    with pytest.raises(ValueError, match="noise"):
        pairs.generate(TASK, root, range(4), noise=GraspNoise(0.01), progress=False)


def test_truncated_and_garbage_files_name_the_file(pair_root, tmp_path):
    root, _ = pair_root
    src = pairs.chunk_paths(root / TASK)[-1]
    trunc = tmp_path / "truncated.h5"
    data = src.read_bytes()
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(pairs.PairFileError, match="truncated.h5"):
        pairs.read_chunk(trunc)
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(pairs.PairFileError, match="garbage.h5"):
        PairDataset.load([garbage])
    missing = tmp_path / "missing_field.h5"
    shutil.copy(src, missing)
    with h5py.File(missing, "a") as f:
        del f["clean/action"]
    with pytest.raises(pairs.PairFileError, match=r"missing_field.h5.*clean/action"):
        pairs.read_chunk(missing)
    with pytest.raises(pairs.PairFileError, match="nowhere.h5"):
        pairs.read_chunk(tmp_path / "nowhere.h5")
    bad_side = tmp_path / "bad.h5"
    shutil.copy(src, bad_side)
    bad_side.with_suffix(".json").write_text("{not json")
    with pytest.raises(pairs.PairFileError, match="bad.json"):
        pairs.read_sidecar(bad_side)


def test_composed_goal_hook(pair_root, tmp_path):
    root, _ = pair_root
    src = pairs.chunk_paths(root / TASK)[-1]
    dst = tmp_path / TASK
    dst.mkdir()
    shutil.copy(src, dst / src.name)
    shutil.copy(src.with_suffix(".json"), dst / src.with_suffix(".json").name)
    with pytest.raises(pairs.PairFileError, match=src.name):
        PairDataset.load(dst, goal="composed")
    with h5py.File(dst / src.name, "a") as f:
        f["goal_composed"] = np.full(f["clean/rgb"].shape, 7, dtype=np.uint8)
    ds = PairDataset.load(dst, goal="composed", image_size=32)
    assert int(ds.goal_img.min()) == int(ds.goal_img.max()) == 7
    real = PairDataset.load(dst, goal="real", image_size=32)
    assert not (real.goal_img == 7).all()
    # a separate composed-goal file keyed by (task, seed)
    side = json.loads(src.with_suffix(".json").read_text())
    goal_file = tmp_path / "goals.h5"
    with h5py.File(goal_file, "w") as f:
        f.attrs["task"] = TASK
        f["seed"] = np.asarray(side["seeds"])
        f["goal_composed"] = np.full((len(side["seeds"]), 128, 128, 3), 9, dtype=np.uint8)
    ds = PairDataset.load(src, goal="composed", image_size=32, goal_files=[goal_file])
    assert int(ds.goal_img.max()) == 9
