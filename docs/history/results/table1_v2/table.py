"""The fifth round's Table 1 on the v2 tasks from its rows: success per condition (mean +- std over the
seed sets), the transitions against "without", and with vs with-restore episode by episode.

    .venv/bin/python docs/results/table1_v2/table.py docs/results/table1_v2/episodes.jsonl
"""
import json, sys, collections, statistics as st
path = sys.argv[1]
rows = [json.loads(l) for l in open(path)]
idx = {(r['task'], r['condition'], r['seed_set'], r['episode']): r for r in rows}
tasks = ["StackBlocks-v2", "SortShape-v2", "InsertPeg-v2", "StackCups-v2", "PlaceCups-v2"]
paper = {"StackBlocks-v2": (66.7, 76.0), "SortShape-v2": (46.0, 60.0), "InsertPeg-v2": (65.3, 82.7), "StackCups-v2": (40.0, 65.3), "PlaceCups-v2": (21.3, 45.3)}
conds = ["without", "with", "oracle", "with-restore"]
def rate(t, c):
    per = collections.defaultdict(list)
    for (tt, cc, s, e), r in idx.items():
        if tt == t and cc == c: per[s].append(r['success'])
    vals = [100 * sum(v) / len(v) for v in per.values()]
    if not vals: return 0.0, 0.0, 0
    return st.mean(vals), (st.pstdev(vals) if len(vals) > 1 else 0.0), sum(len(v) for v in per.values())
print("| condition | " + " | ".join(t.removesuffix("-v2") for t in tasks) + " | average |")
print("|---|" + "---|" * (len(tasks) + 1))
print("| paper: 3D Diffuser Actor -> + GraspCorrect | " + " | ".join(f"{paper[t][0]} -> {paper[t][1]}" for t in tasks) + " | 47.9 -> 65.9 |")
for c in conds:
    cells = [rate(t, c) for t in tasks]
    if any(n == 0 for _, _, n in cells): continue
    name = {"with": "**with GraspCorrect**", "with-restore": "with, o_t(g)-W by rewinding (`with-restore`)"}.get(c, c)
    print(f"| {name} | " + " | ".join(f"{m:.1f} ± {s:.1f}" for m, s, _ in cells) + f" | {st.mean(m for m, _, _ in cells):.1f} |")
print()
print("| task | condition | failure -> success | success -> failure | kept success | kept failure |")
print("|---|---|---|---|---|---|")
for t in tasks:
    for c in ("with", "oracle", "with-restore"):
        n = collections.Counter()
        for (tt, cc, s, e), r in idx.items():
            if tt == t and cc == c:
                w = idx[(t, "without", s, e)]['success']
                n[(w, r['success'])] += 1
        if sum(n.values()):
            print(f"| {t} | {c} | {n[(False, True)]} | {n[(True, False)]} | {n[(True, True)]} | {n[(False, False)]} |")
# with vs with-restore per episode
flip = collections.Counter()
for t in tasks:
    for (tt, cc, s, e), r in idx.items():
        if tt == t and cc == "with" and (t, "with-restore", s, e) in idx:
            o = idx[(t, "with-restore", s, e)]['success']
            if o != r['success']: flip[(t, o, r['success'])] += 1
print()
print({f"{t}: restore {'S' if a else 'F'} -> twin {'S' if b else 'F'}": n for (t, a, b), n in sorted(flip.items())})
