"""Success of the scripted experts per task and grasp-noise level, resumable and shardable.

Each finished episode is appended to ``episodes.jsonl`` (one JSON object a line, flushed and
fsynced), so an interrupted run resumes where it stopped and shards can run in separate processes
or machines and be merged by concatenating their files.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.jsonl import append_row, open_append, read_results


@dataclass(frozen=True)
class Job:
    task: str
    noise_scale: float
    seed: int

    @property
    def key(self) -> str:
        return f"{self.task}|{self.noise_scale:g}|{self.seed}"


def jobs(tasks: Sequence[str], noise_scales: Sequence[float], seeds: Iterable[int], shard: int = 0, num_shards: int = 1) -> list[Job]:
    if not 0 <= shard < num_shards:
        raise ValueError(f"shard must be in [0, {num_shards}); got {shard}")
    for s in noise_scales:
        GraspNoise.scaled(s)  # validates before any simulation starts
    all_jobs = [Job(t, float(s), int(seed)) for t in tasks for s in noise_scales for seed in seeds]
    return all_jobs[shard::num_shards]


def run(jobs_: Sequence[Job], out_dir: Path, progress: bool = True, fresh_scene: bool = False) -> list[dict]:
    """Run the jobs not yet in ``out_dir/episodes.jsonl`` and return every result there.

    ``fresh_scene``: rebuild the scene before each episode, so that its outcome does not depend
    on the episodes run before it in the same process (PhysX keeps state across resets). Rows
    record it, and a folder holds rows of one kind only.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "episodes.jsonl"
    previous = read_results(path)
    other = [r for r in previous if bool(r.get("fresh_scene", False)) != fresh_scene]
    if other:
        raise ValueError(f"{path} holds {len(other)} rows run with fresh_scene={not fresh_scene}; this run has "
                         f"fresh_scene={fresh_scene}: use another --out, or move those rows aside")
    done = {f"{r['task']}|{r['noise_scale']:g}|{r['seed']}" for r in previous}
    todo = [j for j in jobs_ if j.key not in done]
    envs, experts = {}, {}
    with open_append(path) as f:
        for job in tqdm(todo, desc="expert episodes", disable=not progress, unit="ep"):
            if job.task not in envs:
                envs[job.task] = make_env(job.task)
            key = (job.task, job.noise_scale)
            if key not in experts:
                experts[key] = ScriptedExpert(envs[job.task], noise=GraspNoise.scaled(job.noise_scale))
            r = experts[key].run_episode(job.seed, options=dict(reconfigure=True) if fresh_scene else None)
            row = dict(task=job.task, noise_scale=job.noise_scale, seed=job.seed, success=bool(r.success[0]),
                       seconds=round(r.seconds, 4), steps=r.steps, ik_failed=bool(r.ik_failed[0]),
                       noise_offset=[round(float(x), 5) for x in r.noise_offset[0]],
                       **{k: _scalar(r.info[k][0]) for k in END_STATE if k in r.info})
            row["cause"] = failure_cause(row)
            if fresh_scene:
                row["fresh_scene"] = True
            append_row(f, row)
    for env in envs.values():
        env.close()
    return read_results(path)


#: A task of several grasps says how far it got: its info field and the word for it.
PROGRESS = {"mugs_hanging": "hung", "blocks_stacked": "stacked", "cups_nested": "nested"}
#: The episode's last ``info`` fields a row keeps (what the failure causes are read from).
END_STATE = ("is_placed", "is_grasped", "is_static", *PROGRESS)


def _scalar(v):
    return v.item() if hasattr(v, "item") else v


def failure_cause(row: dict) -> str | None:
    """Why an episode failed, from its last state: ``None`` for a success, else the first of
    ``ik`` (a plan's IK did not converge), ``held`` (the object still grasped), ``not placed``
    (released away from its place; a task of several grasps says how far it got), ``moving`` (placed
    but not at rest)."""
    if row["success"]:
        return None
    if row.get("ik_failed"):
        return "ik"
    if row.get("is_grasped"):
        return "held"
    if not row.get("is_placed", False):
        done = [f"{row[k]} {word}" for k, word in PROGRESS.items() if k in row]
        return f"not placed ({', '.join(done)})" if done else "not placed"
    return "moving"


def failure_table(results: Sequence[dict]) -> str:
    """Markdown: failures per task and noise level by cause (rows written before causes were
    recorded count as ``unrecorded``)."""
    groups = defaultdict(lambda: defaultdict(int))
    for r in results:
        if not r["success"]:
            groups[(r["task"], float(r["noise_scale"]))][r.get("cause") or "unrecorded"] += 1
    lines = ["| task | noise | failures by cause |", "|---|---|---|"]
    for (task, scale), causes in sorted(groups.items()):
        lines.append(f"| {task} | x{scale:g} | " + ", ".join(f"{c}: {n}" for c, n in sorted(causes.items())) + " |")
    return "\n".join(lines)


def summarize(results: Sequence[dict]) -> dict:
    """{task: {noise_scale: {"success": rate, "n": count, "seconds": mean}}}."""
    groups = defaultdict(list)
    for r in results:
        groups[(r["task"], float(r["noise_scale"]))].append(r)
    table: dict = defaultdict(dict)
    for (task, scale), rows in sorted(groups.items()):
        table[task][scale] = dict(success=float(np.mean([r["success"] for r in rows])), n=len(rows),
                                  seconds=float(np.mean([r["seconds"] for r in rows])))
    return dict(table)


def markdown_table(summary: dict) -> str:
    scales = sorted({s for row in summary.values() for s in row})
    head = "| task | " + " | ".join(f"noise x{s:g}" for s in scales) + " | drop at x1 (points) | s/episode |"
    lines = [head, "|" + "---|" * (len(scales) + 3)]
    for task, row in summary.items():
        cells = [f"{100 * row[s]['success']:.0f}% (n={row[s]['n']})" if s in row else "-" for s in scales]
        drop = f"{100 * (row[0.0]['success'] - row[1.0]['success']):.0f}" if 0.0 in row and 1.0 in row else "-"
        secs = np.mean([v["seconds"] for v in row.values()])
        lines.append(f"| {task} | " + " | ".join(cells) + f" | {drop} | {secs:.2f} |")
    return "\n".join(lines)
