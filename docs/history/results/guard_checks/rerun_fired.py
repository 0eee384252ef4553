"""Rerun, with the hook's present defaults, the 'with' episodes where the object-tipped guard fired
in an earlier run (argv[2]); compare with the no-guard rows (argv[1])."""
import sys, json
from pathlib import Path
from ms_graspcorrect.jsonl import read_results
from ms_graspcorrect.envs import make_env, episode_steps, prepare_runtime
from ms_graspcorrect.baselines.policies import load_policy
from ms_graspcorrect.evaluation.correction import run_episode, hook_for
prepare_runtime()
old = {(r["task"], r["policy"], r["seed_set"], r["episode"]): r for r in read_results(Path(sys.argv[1]) / "episodes.jsonl") if r["condition"] == "with"}
fired = [r for r in read_results(Path(sys.argv[2]) / "episodes.jsonl") if r["condition"] == "with" and any("object-tipped" in g["reason"] for g in r.get("grasps", []))]
flips = fires = 0
for r in fired:
    k = (r["task"], r["policy"], r["seed_set"], r["episode"])
    env = make_env(r["task"], max_episode_steps=episode_steps(r["task"]))
    row = run_episode(env, hook_for(env, "with"), load_policy(r["policy"], env, r["task"]), seed=1000 * r["seed_set"] + r["episode"],
                      max_steps=episode_steps(r["task"]), fresh_scene=True)
    env.close()
    f = any("object-tipped" in g["reason"] for g in row.get("grasps", []))
    fires += f
    flips += row["success"] != old[k]["success"]
    print(k, "no guard", old[k]["success"], "8 mm", r["success"], "now", row["success"], "fired now", f,
          [g["reason"][:45] for g in row.get("grasps", []) if "object-tipped" in g["reason"]], flush=True)
print("episodes", len(fired), "fired now", fires, "flips against no guard", flips)
