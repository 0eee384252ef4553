"""Composed goals for stored pairs: written per task, readable as the dataset's composed goals."""

from __future__ import annotations

import h5py
import numpy as np

from ms_graspcorrect.training.compose_goals import compose_all
from ms_graspcorrect.training.data import PairDataset
from ms_graspcorrect.training.pairs import find_chunks, read_chunk

from .conftest import TASK


def test_composed_goals_round_trip_into_the_dataset(pair_root, tmp_path):
    root, _ = pair_root
    written = compose_all(root, tmp_path / "goals", progress=False)
    assert set(written) == {TASK}
    with h5py.File(written[TASK], "r") as f:
        seeds, goals, ok = f["seed"][()], f["goal_composed"][()], f["ok"][()]
    assert sorted(seeds.tolist()) == [0, 1, 2, 3] and ok.all()
    # Each composed goal looks more like the real goal (the clean frame) than the input does.
    chunks = {int(s): (d, k) for p in find_chunks([root]) for d in [read_chunk(p)] for k, s in enumerate(d["seed"])}
    for s, goal in zip(seeds, goals):
        d, k = chunks[int(s)]
        real, cur = d["clean/rgb"][k].astype(float), d["noisy/rgb"][k].astype(float)
        assert np.abs(goal - real).mean() < np.abs(cur - real).mean()
    data = PairDataset.load([root], goal="composed", image_size=64, goal_files=list(written.values()))
    real = PairDataset.load([root], goal="real", image_size=64)
    assert len(data) == 4 and not np.array_equal(data.goal_img.numpy(), real.goal_img.numpy())


def test_goals_from_the_detectors_contacts(pair_root, tmp_path):
    """--contacts detected: the goals the hook would compose (the offline detector on o_t(g)-W)."""
    root, _ = pair_root
    ref = compose_all(root, tmp_path / "ref", progress=False)[TASK]
    det = compose_all(root, tmp_path / "det", progress=False, contacts="detected")[TASK]
    with h5py.File(ref, "r") as f, h5py.File(det, "r") as g:
        assert g["seed"][()].tolist() == f["seed"][()].tolist() and g["ok"][()].all()
        a, b = f["goal_composed"][()].astype(float), g["goal_composed"][()].astype(float)
    assert not np.array_equal(a, b)  # other contacts, other goals
