"""Seconds per correction, stage by stage, from an evaluation's own rows (this CPU, local compute;
VLM time, where a VLM answered, is part of ``detection``).

    .venv/bin/python benchmarks/correction_cost.py docs/results/grasp_decides_round8/episodes.jsonl

Prints, per task, the median of each stage over the "with" episodes whose hook fired: kept grasps
(the gate's verdict) and re-grasps separately. ``total`` is the correction up to the plan;
``look_again`` is the second look once the hand has backed off (a render, the object seen again,
and a new plan when it moved), and ``all local`` their sum, the whole local compute of a
correction. The execution's env steps are not counted: they replace the policy's own steps.
"""

from __future__ import annotations

import sys
from pathlib import Path
from collections import defaultdict

import numpy as np

from ms_graspcorrect.jsonl import read_results

STAGES = ("frames", "perception", "choice", "detection", "goal", "route", "action", "plan", "total", "look_again",
          "all local")


def main(paths: list[str]) -> None:
    groups = defaultdict(list)
    for path in paths:
        for r in read_results(Path(path)):
            if r["condition"] != "with" or "seconds" not in r:
                continue
            kind = "re-grasp" if r.get("outcome") == "corrected" else "kept"
            seconds = dict(r["seconds"])
            seconds["all local"] = seconds.get("total", 0.0) + seconds.get("look_again", 0.0)
            groups[(r["task"], kind)].append(seconds)
    print("| task | verdict | n | " + " | ".join(STAGES) + " |")
    print("|---|---|---|" + "---|" * len(STAGES))
    every = defaultdict(list)
    for (task, kind), rows in sorted(groups.items()):
        cells = []
        for s in STAGES:
            v = [r[s] for r in rows if s in r]
            every[(kind, s)] += v
            cells.append(f"{np.median(v):.3f}" if v else "-")
        print(f"| {task} | {kind} | {len(rows)} | " + " | ".join(cells) + " |")
    for kind in ("kept", "re-grasp"):
        cells = [f"{np.median(every[(kind, s)]):.3f}" if every[(kind, s)] else "-" for s in STAGES]
        n = len(every[(kind, "total")])
        if n:
            print(f"| **all** | {kind} | {n} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1:] or ["results/correction/episodes.jsonl"])
