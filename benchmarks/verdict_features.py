"""How the stability model's features of the policy's grasp read on realistic frames against the
exact frames of the same episode, at the same grasp moment.

    python benchmarks/verdict_features.py --exact ROWS ... --realistic ROWS ...

``--exact``: rows of the condition ``with``; ``--realistic``: rows of ``with-realistic``; each ROWS
an episodes.jsonl file or a folder holding one (the first listed wins). Paired by task, policy and
seed where both hooks judged the grasp at the same step (a grasp moment the realistic hook found
later is another pose). Per task: the realistic minus exact reading of each feature the verdict
reads (``overlap_mm`` only where neither reads the full pad, 19 mm; ``width_mm`` only where both
found contacts), as median [10th, 90th percentile]; then every pair whose verdict changed, with
both readings and the three conditions' outcomes where ``--without`` rows are given (a change
from one failed criterion to another is counted, not listed). Reads rows
only: a second.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from sensing_table import _rows as read_rows

FEATURES = ("overlap_mm", "width_mm", "face_deg", "patch")
FULL_PAD_MM = 19.0  # StabilityConfig.pad_half_length twice: the overlap cannot read more


def pairs(exact_paths: list[str], realistic_paths: list[str]) -> list[tuple[tuple, dict, dict]]:
    """(task, policy, seed), the exact row, the realistic row: the grasp judged at the same step."""
    key = lambda r: (r["task"], r["policy"], r["seed"])  # noqa: E731
    exact = {key(r): r for r in read_rows(exact_paths) if r["condition"] == "with" and r.get("policy_grasp")}
    out = []
    for r in read_rows(realistic_paths):
        e = exact.get(key(r))
        if r["condition"] == "with-realistic" and r.get("policy_grasp") and e is not None and e.get("step") == r.get("step"):
            out.append((key(r), e, r))
    return out


def differences(pairs_: list, feature: str) -> list[float]:
    """Realistic minus exact ``feature`` of the policy's grasp over ``pairs_``, where both read it."""
    out = []
    for _, e, r in pairs_:
        a, b = e["policy_grasp"].get(feature), r["policy_grasp"].get(feature)
        if a is None or b is None:
            continue
        if feature == "overlap_mm" and max(a, b) >= FULL_PAD_MM or feature == "width_mm" and min(a, b) <= 0:
            continue
        out.append(b - a)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--exact", nargs="+", required=True)
    ap.add_argument("--realistic", nargs="+", required=True)
    ap.add_argument("--without", nargs="*", default=[])
    args = ap.parse_args()
    paired = pairs(args.exact, args.realistic)
    by_task = defaultdict(list)
    for p in paired:
        by_task[p[0][0]].append(p)
    print(f"{len(paired)} grasps judged at the same step under both conditions\n")
    print("| task | pairs | " + " | ".join(f"{f}, realistic - exact" for f in FEATURES) + " |")
    print("|---|---|" + "---|" * len(FEATURES))
    for task in sorted(by_task):
        cells = []
        for f in FEATURES:
            d = np.asarray(differences(by_task[task], f))
            cells.append(f"{np.median(d):+.2f} [{np.percentile(d, 10):+.2f}, {np.percentile(d, 90):+.2f}] (n={len(d)})"
                         if len(d) else "-")
        print(f"| {task} | {len(by_task[task])} | " + " | ".join(cells) + " |")
    without = {(r["task"], r["policy"], r["seed"]): r["success"] for r in read_rows(args.without) if r["condition"] == "without"}
    verdict = lambda pg: pg.get("reason") or "stable"  # noqa: E731
    other = sum(verdict(e["policy_grasp"]) != verdict(r["policy_grasp"]) for _, e, r in paired)
    changed = [(k, e, r) for k, e, r in paired if e["policy_grasp"]["stable"] != r["policy_grasp"]["stable"]]
    print(f"\n{other} failed criteria or verdicts changed; {len(changed)} verdicts changed between stable and not "
          "(exact -> realistic; outcomes without / exact / realistic):\n")
    for (task, _, seed), e, r in sorted(changed):
        a, b = e["policy_grasp"], r["policy_grasp"]
        read = lambda pg: ", ".join(f"{f} {pg.get(f)}" for f in FEATURES)  # noqa: E731
        w = without.get((task, e["policy"], seed))
        outcomes = f"{'-' if w is None else int(w)} / {int(e['success'])} / {int(r['success'])}"
        print(f"- {task} {seed}: {verdict(a)} ({read(a)}) -> {verdict(b)} ({read(b)}); {outcomes}")


if __name__ == "__main__":
    main()
