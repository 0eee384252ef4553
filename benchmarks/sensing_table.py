"""The robustness table of docs/results.md: per task, without / with (exact sensing) / with
(realistic sensing), the transitions of each hooked condition against the same episode without
the hook, the share of the exact gain kept under realistic sensing, and whether the task meets
issue 30's bar (:data:`BAR_GAIN`).

    python benchmarks/sensing_table.py REALISTIC_ROWS EXACT_ROWS [EXACT_ROWS ...] [--oracle-rows ROWS ...] [--seed-sets N ...]
        [--second-draw ROWS ...]

REALISTIC_ROWS: episodes.jsonl files (or folders holding one) with condition ``with-realistic``;
EXACT_ROWS: those with ``without`` and ``with`` for the same tasks, policies and seeds (and
``oracle`` where they hold it: the gap closed toward it, (with - without) / (oracle - without));
``--oracle-rows``: more rows of which only the ``oracle`` ones are read (an earlier hook's run,
whose oracle re-grasps at the reference grasp just the same). The folders may be given in any
split (each row is placed by its condition); where two hold a row of the same episode and
condition, the one listed first is read. ``--seed-sets``: only the rows of those seed sets.
``--second-draw``: ``with-realistic`` rows of the same episodes under a second draw of the sensor's
noise (``--hook.sensing.seed 1``); a second table then gives each draw's realistic success, losses
and share of the exact gain, and the bar judged on both draws together (twice the episodes: a
task moves by up to 10 points from one draw to the next, docs/results.md).
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

from ms_graspcorrect.evaluation.with_without import transitions
from ms_graspcorrect.jsonl import read_results

#: Issue 30's bar, per task: at most one success lost in 30 (one, in fewer episodes), and at least
#: this share of the exact gain kept.
BAR_GAIN = 0.75


def _rows(paths: list[str]) -> list[dict]:
    """The rows of ``paths``; an episode's row of one condition found in more than one of them is
    taken from the first (list newer rows before older ones of the same episodes)."""
    seen, out = set(), []
    for p in paths:
        p = Path(p)
        f = p / "episodes.jsonl" if p.is_dir() else p
        if not f.is_file():  # a root of per-task folders, or a typo: silently empty, it paired nothing
            raise SystemExit(f"{p}: no episodes.jsonl there (pass the folders that hold one, e.g. {p}/*/*)")
        for r in read_results(f):
            key = (r["task"], r["policy"], r["condition"], r["seed_set"], r["episode"])
            if key not in seen:
                seen.add(key)
                out.append(r)
    return out


def table(realistic: list[dict], exact: list[dict]) -> str:
    by = defaultdict(dict)  # (task, policy) -> condition -> {(seed_set, episode): row}
    for r in exact + realistic:
        by[(r["task"], r["policy"])].setdefault(r["condition"], {})[(r["seed_set"], r["episode"])] = r
    lines = ["| task | policy | n | without | with, exact | with, realistic | exact F->S / S->F | realistic F->S / S->F | "
             "kept for perception | realistic gain / exact gain | oracle | gap closed, exact / realistic | issue 30's bar |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    totals = defaultdict(int)
    for (task, policy), cond in sorted(by.items()):
        if "with-realistic" not in cond or "without" not in cond or "with" not in cond:
            continue
        keys = sorted(set(cond["with-realistic"]) & set(cond["without"]) & set(cond["with"]))
        n = len(keys)
        s = {c: sum(cond[c][k]["success"] for k in keys) for c in ("without", "with", "with-realistic")}

        paired = [cond[c][k] for c in ("without", "with", "with-realistic") for k in keys]
        moves = {c: transitions(paired).get(f"{task}|{policy}|{c}", {"F->S": 0, "S->F": 0}) for c in ("with", "with-realistic")}
        kept = sum("perception-uncertain" in str(cond["with-realistic"][k].get("reason", "")) for k in keys)
        gain_e, gain_r = s["with"] - s["without"], s["with-realistic"] - s["without"]
        ratio = f"{gain_r / gain_e:.2f}" if gain_e > 0 else "-"
        (efs, esf), (rfs, rsf) = ((moves[c]["F->S"], moves[c]["S->F"]) for c in ("with", "with-realistic"))
        pct = {c: f"{100 * v / n:.1f}" for c, v in s.items()}
        name = policy.rsplit(":", 1)[-1]
        oracle, gap = "-", "-"
        if "oracle" in cond and all(k in cond["oracle"] for k in keys):
            o = sum(cond["oracle"][k]["success"] for k in keys)
            oracle = f"{100 * o / n:.1f}"
            if o > s["without"]:
                gap = f"{gain_e / (o - s['without']):.2f} / {gain_r / (o - s['without']):.2f}"
        met = rsf <= max(1, n // 30) and (gain_e <= 0 or gain_r >= BAR_GAIN * gain_e)
        lines.append(f"| {task} | {name} | {n} | {pct['without']} | {pct['with']} | **{pct['with-realistic']}** | "
                     f"{efs} / {esf} | {rfs} / {rsf} | {kept} | {ratio} | {oracle} | {gap} | {'met' if met else 'not met'} |")
        totals["met"] += met
        totals["tasks"] += 1
        for c, v in s.items():
            totals[c] += v
        totals["n"] += n
        totals["lost"] += rsf
    if totals["n"]:
        n = totals["n"]
        ge, gr = totals["with"] - totals["without"], totals["with-realistic"] - totals["without"]
        lines.append(f"| all | | {n} | {100 * totals['without'] / n:.1f} | {100 * totals['with'] / n:.1f} | "
                     f"**{100 * totals['with-realistic'] / n:.1f}** | | {totals['lost']} lost in all | | "
                     f"{gr / ge:.2f} | | | {totals['met']} of {totals['tasks']} |" if ge > 0 else "")
    return "\n".join(lines)


def draws_table(first: list[dict], second: list[dict], exact: list[dict]) -> str:
    """Per task, the realistic rows of two sensing-noise draws against the same exact rows: each
    draw's success, losses (S->F against without) and share of the exact gain, and the bar over
    both draws' episodes together (at most one loss in 30, at least :data:`BAR_GAIN` of the gain),
    over the episodes both draws and both exact conditions hold."""
    by = defaultdict(dict)  # (task, policy) -> condition or draw -> {(seed_set, episode): success}
    for name, rows in (("exact", exact), ("draw 0", first), ("draw 1", second)):
        for r in rows:
            cond = r["condition"] if name == "exact" else name
            by[(r["task"], r["policy"])].setdefault(cond, {})[(r["seed_set"], r["episode"])] = bool(r["success"])
    ratio = (lambda g, e: f"{g / e:.2f}" if e > 0 else "-")  # noqa: E731
    lines = ["| task | policy | n per draw | with, exact | realistic, draw 0 / draw 1 | lost, draw 0 / draw 1 | "
             "gain kept, draw 0 / draw 1 | gain kept, both | lost, both | issue 30's bar, both draws |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    met_all = tasks = 0
    for (task, policy), cond in sorted(by.items()):
        if not {"draw 0", "draw 1", "without", "with"} <= set(cond):
            continue
        keys = set(cond["draw 0"]) & set(cond["draw 1"]) & set(cond["without"]) & set(cond["with"])
        n = len(keys)
        s = {c: sum(cond[c][k] for k in keys) for c in ("without", "with", "draw 0", "draw 1")}
        lost = [sum(cond["without"][k] and not cond[d][k] for k in keys) for d in ("draw 0", "draw 1")]
        ge, (g0, g1) = s["with"] - s["without"], (s[d] - s["without"] for d in ("draw 0", "draw 1"))
        met = sum(lost) <= max(1, (2 * n) // 30) and (ge <= 0 or g0 + g1 >= BAR_GAIN * 2 * ge)
        met_all, tasks = met_all + met, tasks + 1
        pct = {c: f"{100 * v / max(n, 1):.1f}" for c, v in s.items()}
        lines.append(f"| {task} | {policy.rsplit(':', 1)[-1]} | {n} | {pct['with']} | {pct['draw 0']} / {pct['draw 1']} | "
                     f"{lost[0]} / {lost[1]} | {ratio(g0, ge)} / {ratio(g1, ge)} | **{ratio(g0 + g1, 2 * ge)}** | "
                     f"{sum(lost)} | {'met' if met else 'not met'} |")
    lines.append(f"| all | | | | | | | | | {met_all} of {tasks} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], usage=__doc__.split("\n\n")[1].strip())
    ap.add_argument("rows", nargs="+", help="episodes.jsonl files or folders holding one, newest first")
    ap.add_argument("--oracle-rows", nargs="*", default=[], help="rows of which only the oracle ones are read")
    ap.add_argument("--seed-sets", nargs="*", type=int, default=None, help="only these seed sets (default: all)")
    ap.add_argument("--second-draw", nargs="*", default=[], help="with-realistic rows of a second sensing-noise draw")
    args = ap.parse_args()
    if len(args.rows) < 2:
        sys.exit(__doc__)
    oracle = [r for r in _rows(args.oracle_rows) if r["condition"] == "oracle"]
    rows = oracle + _rows(args.rows)  # the positional rows' oracle, where they hold one, over --oracle-rows'
    if args.seed_sets is not None:
        rows = [r for r in rows if r["seed_set"] in args.seed_sets]
    real = [r for r in rows if r["condition"] == "with-realistic"]
    exact = [r for r in rows if r["condition"] in ("without", "with", "oracle")]
    print(table(real, exact))
    if args.second_draw:
        second = [r for r in _rows(args.second_draw) if r["condition"] == "with-realistic"
                  and (args.seed_sets is None or r["seed_set"] in args.seed_sets)]
        print("\nTwo draws of the sensor's noise (the rows above, and --second-draw):\n")
        print(draws_table(real, second, exact))


if __name__ == "__main__":
    main()
