import sys
from pathlib import Path
from ms_graspcorrect.jsonl import read_results
old = {(r["task"], r["policy"], r["seed_set"], r["episode"]): r for r in read_results(Path(sys.argv[1]) / "episodes.jsonl") if r["condition"] == "with"}
new = [r for r in read_results(Path(sys.argv[2]) / "episodes.jsonl") if r["condition"] == "with"]
flips = tipped = 0
for r in new:
    k = (r["task"], r["policy"], r["seed_set"], r["episode"])
    o = old.get(k)
    t = [g for g in r.get("grasps", []) if "object-tipped" in g["reason"]]
    tipped += bool(t)
    if o is None: continue
    if o["success"] != r["success"]:
        flips += 1
        print("flip", k, o["success"], "->", r["success"], [g["reason"][:60] for g in r.get("grasps", [])])
print("rows", len(new), "matched", sum(1 for r in new if (r["task"], r["policy"], r["seed_set"], r["episode"]) in old), "flips", flips, "episodes with object-tipped", tipped)
