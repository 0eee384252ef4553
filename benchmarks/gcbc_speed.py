"""GCBC training throughput (samples/s) and inference time per correction on this machine.

    OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/gcbc_speed.py [--threads 1] [--paper-batch 32]

Random images and actions (speed does not depend on content); the normaliser is fitted on random
actions. The paper preset runs at a reduced batch on a CPU (``--paper-batch``); samples/s is
per sample so it compares across batch sizes only roughly (larger batches are a bit more
efficient). Inference = one correction as the hook makes it (``GCBCPolicy.correct``: a 128 x 128
uint8 frame and goal resized to the model's input, encoder once + K reverse chains, diffusers'
schedulers), the median over ``--reps`` calls, with K = 1 and K = 8 (the hook's) samples, DDPM
(100 steps) and DDIM (10 steps).
"""

from __future__ import annotations

import argparse
import time

import torch

from ms_graspcorrect.training.augment import augment
from ms_graspcorrect.gcbc.config import DiffusionConfig, cpu_preset, paper_preset, replace
from ms_graspcorrect.gcbc.model import GCBCModel


def _policy(cfg):
    torch.manual_seed(0)
    p = GCBCModel(cfg)
    a = torch.cat([torch.rand(64, 3) * 0.1 + 0.5, torch.nn.functional.normalize(torch.randn(64, 4), dim=-1)], -1)
    b = a + 0.01 * torch.randn_like(a)
    p.normalizer.fit(a, b)
    return p


def train_speed(cfg, batch: int, steps: int, device: str) -> float:
    p = _policy(cfg).to(device).train()
    opt = torch.optim.Adam(p.parameters(), lr=cfg.lr)
    s = cfg.model.image_size
    cur, goal = torch.rand(batch, 3, s, s), torch.rand(batch, 3, s, s)
    a = p.normalizer.cond_mean.expand(batch, 7).clone()
    g = torch.Generator().manual_seed(0)
    times = []
    for i in range(steps + 2):
        t0 = time.perf_counter()
        c, gl = augment(cur, goal, cfg.augment, g)
        loss, _ = p(c.to(device), gl.to(device), a.to(device), (a + 0.01).to(device))
        opt.zero_grad()
        loss.backward()
        opt.step()
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        if i >= 2:
            times.append(time.perf_counter() - t0)
    return batch * len(times) / sum(times)


def infer_ms(cfg, k: int, reps: int, device: str) -> float:
    """Median ms of one correction through the hook's API (``GCBCPolicy.correct``)."""
    import numpy as np

    from ms_graspcorrect.gcbc.policy import GCBCPolicy

    policy = GCBCPolicy(_policy(cfg), device=device, num_samples=k)
    rng = np.random.default_rng(0)
    cur, goal = (rng.integers(0, 256, (128, 128, 3), dtype=np.uint8) for _ in range(2))
    a = policy.model.normalizer.cond_mean.cpu().numpy()
    policy.correct(cur, goal, a)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        policy.correct(cur, goal, a)
        times.append(time.perf_counter() - t0)
    return 1000 * float(np.median(times))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--paper-batch", type=int, default=16, help="batch of the paper preset on CPU (paper: 256)")
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--reps", type=int, default=21, help="corrections timed per sampler (the median is reported)")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    paper_batch = 256 if args.device.startswith("cuda") else args.paper_batch
    rows = []
    for name, cfg, batch in (("cpu", cpu_preset(), cpu_preset().batch_size), ("paper", paper_preset(), paper_batch)):
        sps = train_speed(cfg, batch, args.steps, args.device)
        inf = {}
        for label, diff, k in (("ddpm100 K=1", DiffusionConfig(), 1), ("ddpm100 K=8", DiffusionConfig(), 8),
                               ("ddim10 K=1", DiffusionConfig(inference="ddim", inference_steps=10), 1),
                               ("ddim10 K=8", DiffusionConfig(inference="ddim", inference_steps=10), 8)):
            inf[label] = infer_ms(replace(cfg, diffusion=diff), k, args.reps, args.device)
        n = sum(x.numel() for x in _policy(cfg).parameters())
        rows.append((name, batch, n, sps, inf))
    print(f"device={args.device} threads={args.threads}")
    print("| preset | params | train batch | train samples/s | median ms a correction: DDPM 100, K=1 | DDPM 100, K=8 (the hook's) "
          "| DDIM 10, K=1 | DDIM 10, K=8 |")
    print("|---|---|---|---|---|---|---|---|")
    for name, batch, n, sps, inf in rows:
        print(f"| {name} | {n / 1e6:.2f} M | {batch} | {sps:.1f} | {inf['ddpm100 K=1']:.1f} | {inf['ddpm100 K=8']:.1f} "
              f"| {inf['ddim10 K=1']:.1f} | {inf['ddim10 K=8']:.1f} |")


if __name__ == "__main__":
    main()
