"""How a noisy outline judged at the object's known size (``GraspPrior.sized``, docs/sensing.md,
item 9) reads the policy's grasp against the exact view's reading of the same episode.

    python benchmarks/known_size.py --exact EXACT_ROWS ... --before ROWS ... --after ROWS ...

``--exact``: rows of the condition ``with`` (exact sensing); ``--before`` / ``--after``: rows of
``with-realistic`` without and with the objects' sizes in the priors. Each ROWS is an
episodes.jsonl file or a folder holding one (the first listed wins). Paired by task and seed, per
task: how many of the realistic frames were rescaled and by how much (median), how far the
policy's grasp's ``along`` and ``across`` lie from the exact reading (mean absolute difference,
before -> after), and on how many episodes the verdict on the prior agrees with the exact one.
Reads rows only: a second.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from sensing_table import _rows as read_rows


def readings(paths: list[str], condition: str) -> dict[tuple[str, int], dict]:
    """(task, seed) -> the policy's grasp's record (features, object, prior_ok), where it has one."""
    out = {}
    for r in read_rows(paths):
        pg = r.get("policy_grasp") or {}
        if r["condition"] == condition and pg.get("features") and pg.get("prior_ok") is not None:
            out[(r["task"], r["seed"])] = pg
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--exact", nargs="+", required=True)
    ap.add_argument("--before", nargs="+", required=True)
    ap.add_argument("--after", nargs="+", required=True)
    args = ap.parse_args()
    exact = readings(args.exact, "with")
    before, after = readings(args.before, "with-realistic"), readings(args.after, "with-realistic")
    by_task = defaultdict(list)
    for k in sorted(set(exact) & set(before) & set(after)):
        by_task[k[0]].append(k)
    print("| task | episodes | rescaled | scale (median) | along off exact | across off exact | prior verdict as exact |")
    print("|---|---|---|---|---|---|---|")
    for task, keys in by_task.items():
        scales = [after[k]["object"].get("size_scale", 1.0) for k in keys]
        up = [s for s in scales if s > 1.0]

        def off(rows, name):
            v = [abs(abs(rows[k]["features"][name]) - abs(exact[k]["features"][name])) for k in keys
                 if rows[k]["features"][name] is not None and exact[k]["features"][name] is not None]
            return f"{np.mean(v):.3f}" if v else "-"

        agree = lambda rows: sum(rows[k]["prior_ok"] == exact[k]["prior_ok"] for k in keys)  # noqa: E731
        print(f"| {task} | {len(keys)} | {len(up)} | {np.median(up) if up else 1.0:.2f} | {off(before, 'along')} -> "
              f"{off(after, 'along')} | {off(before, 'across')} -> {off(after, 'across')} | {agree(before)} -> {agree(after)} |")


if __name__ == "__main__":
    main()
