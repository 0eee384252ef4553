"""How the hook reads under realistic sensing against its exact-sensing twin, from rows.

Pairs each realistic episode with the same seed's exact one and prints two tables:

- the second look: where both corrections lie within 8 mm and 5 deg of each other and both
  looks measured a move, how far apart the two moves are and how often they agree on following;
- the policy's grasp, judged at the same step: how much deeper the realistic view reads the
  pads' overlap with the object (both under the pad's full length), and how often both views
  fall on the same side of ``StabilityConfig.min_overlap`` (too shallow or not).

    python benchmarks/sensing_pairs.py docs/results/realistic_sensing_round6 \\
        docs/results/realistic_sensing_round3/exact

Each argument is a folder of ``{v1,v2,stock}/episodes.jsonl`` (realistic first, exact second).
docs/results.md ("What the second look now reads") quotes it. Reads rows only: a second.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ms_graspcorrect.correction.stability import StabilityConfig
from ms_graspcorrect.jsonl import read_results


def rows(folder: str, condition: str) -> dict[tuple[str, int], dict]:
    return {(r["task"], r["seed"]): r for path in sorted(Path(folder).glob("*/episodes.jsonl"))
            for r in read_results(path) if r["condition"] == condition}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("realistic")
    ap.add_argument("exact")
    args = ap.parse_args()
    real, exact = rows(args.realistic, "with-realistic"), rows(args.exact, "with")
    shifts, turns, same = [], [], 0
    for key, r in real.items():
        e = exact.get(key)
        la, le = r.get("look_again") or {}, (e or {}).get("look_again") or {}
        if "shift_mm" not in la or "shift_mm" not in le or r.get("shift_mm") is None or e.get("shift_mm") is None:
            continue
        if abs(r["shift_mm"] - e["shift_mm"]) > 8 or abs(r["turn_deg"] - e["turn_deg"]) > 5:
            continue
        shifts.append(abs(la["shift_mm"] - le["shift_mm"]))
        turns.append(abs(la["turn_deg"] - le["turn_deg"]))
        same += la["followed"] == le["followed"]
    if not shifts:
        raise SystemExit("no paired second looks in these folders")
    s, t = np.array(shifts), np.array(turns)
    print("| looks paired | shift difference, median / 90th pct (mm) | turn difference, median / 90th pct (deg) "
          "| within 2 mm and 3 deg | same verdict (follow or not) |")
    print("|---|---|---|---|---|")
    print(f"| {len(s)} | {np.median(s):.2f} / {np.percentile(s, 90):.2f} | {np.median(t):.2f} / {np.percentile(t, 90):.2f} "
          f"| {int(((s <= 2) & (t <= 3)).sum())} | {same} |")
    deeper, sides, least = [], 0, 1000 * StabilityConfig().min_overlap
    full = 1000 * StabilityConfig().pad_half_length * 2 - 0.1
    for key, r in real.items():
        e = exact.get(key) or {}
        a, b = (r.get("policy_grasp") or {}).get("overlap_mm"), (e.get("policy_grasp") or {}).get("overlap_mm")
        if a is None or b is None or r.get("step") != e.get("step") or min(a, b) >= full:
            continue
        deeper.append(a - b)
        sides += (a >= least) == (b >= least)
    d = np.array(deeper)
    print()
    print("| policy grasps paired | overlap read deeper, mean / median (mm) | same side of min_overlap |")
    print("|---|---|---|")
    print(f"| {len(d)} | {d.mean():.2f} / {np.median(d):.2f} | {sides} |")


if __name__ == "__main__":
    main()
