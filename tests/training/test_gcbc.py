"""The GCBC policy on real generated pairs: overfitting, exact save/load and resume, DDP."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from ms_graspcorrect.gcbc import geometry
from ms_graspcorrect.gcbc.config import from_dict, to_dict
from ms_graspcorrect.training.data import PairDataset
from ms_graspcorrect.training.grasp_accuracy import evaluate
from ms_graspcorrect.training.trainer import load_policy, read_checkpoint, save_checkpoint, train
from ms_graspcorrect.gcbc.config import replace
from ms_graspcorrect.gcbc.model import GCBCModel, NoiseSchedule

from .conftest import tiny_config


@pytest.fixture(scope="module")
def tiny_data(pair_root):
    return PairDataset.load(pair_root[0], image_size=32)


def test_relative_compose_round_trip_and_quaternion_sign():
    g = torch.Generator().manual_seed(0)
    a = torch.cat([torch.rand(16, 3, generator=g), geometry.quat_normalize(torch.randn(16, 4, generator=g))], -1)
    b = torch.cat([torch.rand(16, 3, generator=g), geometry.quat_normalize(torch.randn(16, 4, generator=g))], -1)
    back = geometry.compose(a, geometry.relative(a, b))
    pos, rot = geometry.pose_errors(back, b)
    assert pos.max() < 1e-5 and rot.max() < 1e-2
    flipped = torch.cat([b[:, :3], -b[:, 3:]], -1)
    assert geometry.pose_errors(b, flipped)[1].max() < 1e-2
    assert torch.allclose(geometry.relative(a, b), geometry.relative(a, flipped), atol=1e-6)


def test_overfits_tiny_dataset(tiny_data, tmp_path):
    cfg = tiny_config(steps=300, augment=tiny_config().augment.__class__(enabled=False))
    train(cfg, tiny_data, tmp_path, progress=False)
    res = evaluate(load_policy(tmp_path / "checkpoint.pt"), tiny_data, deterministic=True)["tasks"]["all"]
    assert res["pos_mm"]["after"] < 0.5 * res["pos_mm"]["before"], res
    assert res["rot_deg"]["after"] < 0.5 * res["rot_deg"]["before"], res
    assert res["sqdist"]["after"] < 0.3 * res["sqdist"]["before"], res
    # diffusers' samplers on the trained model: the DDPM chain (K = 4) and DDIM in 10 steps
    policy = load_policy(tmp_path / "checkpoint.pt")
    for inference in ("ddpm", "ddim"):
        policy.schedule = NoiseSchedule(replace(cfg.diffusion, inference=inference))
        r = evaluate(policy, tiny_data, num_samples=4)["tasks"]["all"]
        assert r["sqdist"]["after"] < 0.3 * r["sqdist"]["before"], (inference, r)
        assert r["pos_mm"]["after"] < 0.6 * r["pos_mm"]["before"], (inference, r)
        assert r["rot_deg"]["after"] < 0.6 * r["rot_deg"]["before"], (inference, r)


def test_geometric_route_scored_on_the_same_pairs(pair_root, tiny_data, tmp_path):
    """evaluate_gcbc --geometric: the detector on each pair's o_t(g)-W, its pose in the base frame."""
    from ms_graspcorrect.cli import evaluate_gcbc

    root = pair_root[0]
    train(tiny_config(steps=5), tiny_data, tmp_path / "run", progress=False)
    res = evaluate_gcbc.run(["--checkpoint", str(tmp_path / "run" / "checkpoint.pt"), "--data", str(root),
                             "--split", "all", "--geometric", "--out", str(tmp_path), "--name", "e"])
    row = res["tasks"]["all"]
    assert row["n"] == 4 and not res["geometric_detection_failed"]
    # on this package's own task the detector grasps where the clean expert does: closer than the noisy grasp
    assert row["pos_mm"]["geometric"] < row["pos_mm"]["before"], row
    assert "geometric" in (tmp_path / "e.md").read_text()


def test_cosine_lr_schedule_warms_up_and_decays_to_zero():
    from ms_graspcorrect.training.trainer import lr_scheduler

    cfg = tiny_config(lr=1.0, warmup_steps=10, steps=100, lr_schedule="cosine")
    opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=cfg.lr)
    sched, lrs = lr_scheduler(opt, cfg), []
    for _ in range(cfg.steps):
        lrs.append(sched.get_last_lr()[0])
        opt.step(), sched.step()
    assert lrs[0] == 0.0 and abs(lrs[10] - 1.0) < 1e-6 and lrs[-1] < 1e-3 and lrs[55] < lrs[30]
    with pytest.raises(ValueError, match="lr_schedule"):
        lr_scheduler(opt, tiny_config(lr_schedule="step"))


def test_save_load_round_trip(tiny_data, tmp_path):
    cfg = tiny_config()
    policy = GCBCModel(cfg)
    policy.normalizer.fit(tiny_data.current_action, tiny_data.goal_action)
    save_checkpoint(tmp_path / "c.pt", policy, step=3)
    loaded = load_policy(tmp_path / "c.pt")
    assert from_dict(to_dict(cfg)) == cfg and loaded.config == cfg
    assert _state_equal(policy.state_dict(), loaded.state_dict())
    assert loaded.normalizer.mode == "relative" and bool(loaded.normalizer.fitted)
    img = tiny_data.current_img.float() / 255
    goal = tiny_data.goal_img.float() / 255
    policy.eval()
    assert torch.equal(policy.correct(img, goal, tiny_data.current_action, num_samples=2, seed=5),
                       loaded.correct(img, goal, tiny_data.current_action, num_samples=2, seed=5))
    bad = tmp_path / "bad.pt"
    bad.write_bytes((tmp_path / "c.pt").read_bytes()[:100])
    with pytest.raises(ValueError, match="bad.pt"):
        load_policy(bad)


def _state_equal(a: dict, b: dict) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_state_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_state_equal(x, y) for x, y in zip(a, b))
    if torch.is_tensor(a):
        return torch.equal(a, b)
    return a == b


def test_resume_continues_exactly(tiny_data, tmp_path):
    cfg = tiny_config(steps=12, checkpoint_every=5)
    straight = train(cfg, tiny_data, tmp_path / "straight", progress=False)
    part = train(cfg, tiny_data, tmp_path / "resumed", stop_at=7, progress=False)
    assert part["step"] == 7 and read_checkpoint(tmp_path / "resumed" / "checkpoint.pt")["step"] == 7
    rest = train(cfg, tiny_data, tmp_path / "resumed", resume=True, progress=False)
    assert rest["start_step"] == 7 and rest["step"] == straight["step"] == 12
    a = read_checkpoint(tmp_path / "straight" / "checkpoint.pt")
    b = read_checkpoint(tmp_path / "resumed" / "checkpoint.pt")
    assert _state_equal(a["model"], b["model"]) and _state_equal(a["optimizer"], b["optimizer"])
    assert a["scheduler"] == b["scheduler"] and a["step"] == b["step"]
    with pytest.raises(ValueError, match="another config"):
        train(tiny_config(steps=12, lam=1.0), tiny_data, tmp_path / "resumed", resume=True, progress=False)


DDP_SCRIPT = """
import sys, torch
torch.set_num_threads(1)
sys.path.insert(0, sys.argv[3])
from ms_graspcorrect.training.data import PairDataset
from ms_graspcorrect.training.trainer import train
from tests.training.conftest import tiny_config
res = train(tiny_config(steps=6), PairDataset.load(sys.argv[1], image_size=32), sys.argv[2], progress=False)
torch.save(res["policy"].state_dict(), sys.argv[2] + f"/rank{res['rank']}_weights.pt")
"""


def test_ddp_two_processes_gloo(pair_root, tmp_path):
    script = tmp_path / "ddp_train.py"
    script.write_text(DDP_SCRIPT)
    repo = Path(__file__).resolve().parents[2]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29517",
           str(script), str(pair_root[0]), str(tmp_path / "run"), str(repo)]
    proc = subprocess.run(cmd, env=dict(os.environ, OMP_NUM_THREADS="1"), capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    w0 = torch.load(tmp_path / "run" / "rank0_weights.pt")
    w1 = torch.load(tmp_path / "run" / "rank1_weights.pt")
    assert _state_equal(w0, w1)
    ckpt = read_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert ckpt["step"] == 6 and ckpt["extra"]["world_size"] == 2
    assert _state_equal(ckpt["model"], w0)
    # the two ranks trained on different halves of each batch: the run differs from one process
    single = train(tiny_config(steps=6), PairDataset.load(pair_root[0], image_size=32), tmp_path / "single",
                   progress=False)["policy"].state_dict()
    assert any(not torch.equal(single[k], w0[k]) for k in w0 if k.startswith("encoder"))


def test_policy_api_for_the_hook(pair_root, tiny_data, tmp_path):
    from ms_graspcorrect.training import pairs
    from ms_graspcorrect.gcbc.policy import GCBCPolicy

    model = GCBCModel(tiny_config())
    model.normalizer.fit(tiny_data.current_action, tiny_data.goal_action)
    save_checkpoint(tmp_path / "c.pt", model)
    policy = GCBCPolicy.load(tmp_path / "c.pt")
    d = pairs.read_chunk(pairs.chunk_paths(pair_root[0] / "InsertPeg-v1")[0])
    a_o = policy.correct(d["noisy/rgb"][0], d["clean/rgb"][0], d["noisy/action"][0], seed=3)
    assert a_o.shape == (7,) and abs(np.linalg.norm(a_o[3:]) - 1) < 1e-5
    batch = policy.correct(d["noisy/rgb"][:1], d["clean/rgb"][:1], d["noisy/action"][:1], seed=3)
    assert np.array_equal(batch[0], a_o)


def test_export_keeps_the_policy_and_records_its_provenance(tiny_data, tmp_path):
    import json

    from ms_graspcorrect.training.export import export

    model = GCBCModel(tiny_config())
    model.normalizer.fit(tiny_data.current_action, tiny_data.goal_action)
    save_checkpoint(tmp_path / "run" / "checkpoint.pt", model, step=7)
    (tmp_path / "run" / "run.json").write_text(json.dumps({"git_revision": "abc123"}))
    (tmp_path / "run" / "eval.json").write_text(json.dumps({"tasks": {"all": {"n": 4}}}))
    prov = export(tmp_path / "run" / "checkpoint.pt", tmp_path / "w" / "gcbc.pt", command="train it",
                  eval_json=tmp_path / "run" / "eval.json")
    assert prov["step"] == 7 and prov["run"]["git_revision"] == "abc123" and prov["eval"] == {"all": {"n": 4}}
    assert json.loads((tmp_path / "w" / "gcbc.json").read_text())["command"] == "train it"
    slim = read_checkpoint(tmp_path / "w" / "gcbc.pt")
    assert slim["optimizer"] is None and slim["extra"]["provenance"]["command"] == "train it"
    assert (tmp_path / "w" / "gcbc.pt").stat().st_size < (tmp_path / "run" / "checkpoint.pt").stat().st_size
    loaded = load_policy(tmp_path / "w" / "gcbc.pt")
    assert _state_equal(model.state_dict(), loaded.state_dict())


def test_the_shipped_checkpoint_loads_and_says_where_it_came_from():
    """The package's default GCBC weights (package data, at most 25 MB): a policy for the tasks it
    was trained on, with its training command, data and git revision beside it."""
    from ms_graspcorrect.gcbc.policy import GCBCPolicy
    from ms_graspcorrect.weights import default_gcbc_checkpoint, provenance

    path = default_gcbc_checkpoint()
    assert path.stat().st_size <= 25e6
    prov = provenance(path)
    assert "train-gcbc" in prov["command"] and prov["run"]["git_revision"] and prov["files"]
    policy = GCBCPolicy.load(path)
    assert {"PegInsertionSide-v1", "InsertPeg-v2"} <= set(policy.tasks)
    rgb = np.zeros((128, 128, 3), np.uint8)
    a_o = policy.correct(rgb, rgb, np.array([0.5, 0, 0.1, 0, 1, 0, 0], np.float32), seed=0)
    assert a_o.shape == (7,) and np.isfinite(a_o).all()
