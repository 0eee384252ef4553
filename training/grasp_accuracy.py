"""Grasp accuracy of a GCBC policy on held-out pairs, per task, before and after correction.

Metrics, each against the clean expert's action a*:

* position error (mm) and rotation error (deg) of the TCP pose;
* ``sqdist``: the paper's squared Euclidean distance of the 7-d pose vector [p, q]. The paper's
  numbers (1.88 before, 1.15 after, threshold 1.52 on insert peg) are in RLBench's raw units,
  which do not transfer to these tasks; here each dimension is divided by the training set's
  std of (a - a*) (``ActionNormalizer.error_scale``), so "before" is ~7 (one unit of variance
  per dimension) by construction and the 1.52 threshold is only loosely comparable.

"before" is the executed noisy action a, "after" the policy's a^o, and (when given) "geometric" the
geometric route's pose from the detector's contacts (:mod:`.geometric_baseline`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from ms_graspcorrect.gcbc import geometry
from .data import PairDataset
from ms_graspcorrect.gcbc.model import GCBCModel

THRESHOLD = 1.52  # the paper's "correct grasp" bound on the squared distance


@torch.no_grad()
def predict(policy: GCBCModel, data: PairDataset, batch_size: int = 64, num_samples: int = 8, seed: int = 0,
            deterministic: bool = False) -> torch.Tensor:
    """a^o (N, 7) for every pair of ``data``."""
    policy.eval()
    out = []
    for i in range(0, len(data), batch_size):
        sl = slice(i, i + batch_size)
        out.append(policy.correct(data.current_img[sl].float() / 255, data.goal_img[sl].float() / 255,
                                  data.current_action[sl], num_samples=num_samples, seed=seed + i,
                                  deterministic=deterministic))
    return torch.cat(out)


def metrics(pred: torch.Tensor, current: torch.Tensor, target: torch.Tensor, scale: torch.Tensor,
            geometric: torch.Tensor | None = None) -> dict:
    """Per-pair arrays of the metrics before (current vs target), after (pred vs target) and, when
    given, of the geometric route."""
    res = {}
    for name, a in (("before", current), ("after", pred), ("geometric", geometric)):
        if a is None:
            continue
        pos, rot = geometry.pose_errors(a, target)
        res[name] = dict(pos_mm=(pos * 1000).numpy(), rot_deg=rot.numpy(),
                         sqdist=geometry.squared_distance(a, target, scale).numpy())
    return res


def summarize(data: PairDataset, pred: torch.Tensor, scale: torch.Tensor, geometric: torch.Tensor | None = None) -> dict:
    """{task: {n, before/after (/geometric) means, reductions, share within threshold}} plus "all"."""
    out = {}
    groups = {t: np.flatnonzero(data.tasks == t) for t in sorted(set(data.tasks))}
    groups["all"] = np.arange(len(data))
    for task, idx in groups.items():
        t = torch.from_numpy(idx)
        m = metrics(pred[t], data.current_action[t, :7], data.goal_action[t, :7], scale,
                    None if geometric is None else geometric[t])
        row = {"n": int(len(idx))}
        for k in ("pos_mm", "rot_deg", "sqdist"):
            b, a = float(np.mean(m["before"][k])), float(np.mean(m["after"][k]))
            row[k] = dict(before=round(b, 4), after=round(a, 4), reduction=round(1 - a / b, 4) if b > 0 else None)
            if "geometric" in m:
                g = float(np.mean(m["geometric"][k]))
                row[k].update(geometric=round(g, 4), geometric_reduction=round(1 - g / b, 4) if b > 0 else None)
        row["within_threshold"] = dict(before=round(float(np.mean(m["before"]["sqdist"] < THRESHOLD)), 4),
                                       after=round(float(np.mean(m["after"]["sqdist"] < THRESHOLD)), 4))
        out[task] = row
    return out


def evaluate(policy: GCBCModel, data: PairDataset, num_samples: int = 8, seed: int = 0,
             deterministic: bool = False, geometric: torch.Tensor | None = None) -> dict:
    """Metrics of ``policy`` on ``data`` (pass the test split) and the inference time;
    ``geometric``: the geometric route's (N, 7) poses on the same pairs, scored alongside."""
    t0 = time.perf_counter()
    pred = predict(policy, data, num_samples=num_samples, seed=seed, deterministic=deterministic)
    seconds = time.perf_counter() - t0
    res = summarize(data, pred, policy.normalizer.error_scale.cpu(), geometric)
    return dict(tasks=res, num_samples=num_samples, deterministic=deterministic,
                ms_per_correction=round(1000 * seconds / max(1, len(data)), 2),
                test_seeds={t: sorted(int(s) for s in data.seeds[data.tasks == t]) for t in sorted(set(data.tasks))})


def markdown(result: dict, title: str = "") -> str:
    geo = any("geometric" in r["pos_mm"] for r in result["tasks"].values())
    g_head = " | geometric | reduction" if geo else ""
    head = [f"{name} | after | reduction{g_head}" for name in ("pos err before (mm)", "rot err before (deg)", "sq. dist before")]
    cols = 2 + 3 * (5 if geo else 3) + 2
    lines = [f"### {title}" if title else "",
             "| task | n | " + " | ".join(head) + " | within 1.52 before | after |",
             "|" + "---|" * cols]
    pct = lambda v: f"{100 * v:.0f}%" if v is not None else "-"  # noqa: E731
    for task, r in result["tasks"].items():
        cells = [task, str(r["n"])]
        for k in ("pos_mm", "rot_deg", "sqdist"):
            cells += [f"{r[k]['before']:.2f}", f"{r[k]['after']:.2f}", pct(r[k]["reduction"])]
            if geo:
                cells += [f"{r[k]['geometric']:.2f}", pct(r[k]["geometric_reduction"])]
        cells += [f"{100 * r['within_threshold']['before']:.0f}%", f"{100 * r['within_threshold']['after']:.0f}%"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(line for line in lines if line is not None).strip() + "\n"


def write(result: dict, out: Path, name: str, title: str = "") -> str:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(result, indent=1))
    table = markdown(result, title)
    (out / f"{name}.md").write_text(table)
    return table
