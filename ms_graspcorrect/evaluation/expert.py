"""Success of the scripted experts per task and grasp-noise level, resumable, serial or on Ray.

Each finished episode is appended to ``episodes.jsonl`` (one JSON object a line, flushed and
fsynced) by this process alone, so an interrupted run resumes where it stopped; ``ray`` spreads the
episodes over Ray workers (:mod:`.distributed`).
"""

from __future__ import annotations

import functools
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.distributed import run_jobs
from ms_graspcorrect.jsonl import append_row, open_append, read_results


@dataclass(frozen=True)
class Job:
    task: str
    noise_scale: float
    seed: int

    @property
    def key(self) -> str:
        return f"{self.task}|{self.noise_scale:g}|{self.seed}"


def jobs(tasks: Sequence[str], noise_scales: Sequence[float], seeds: Iterable[int]) -> list[Job]:
    for s in noise_scales:
        GraspNoise.scaled(s)  # validates before any simulation starts
    return [Job(t, float(s), int(seed)) for t in tasks for s in noise_scales for seed in seeds]


class ExpertRunner:
    """Runs expert episodes one after another, keeping an env per task and an expert per noise
    level."""

    def __init__(self, fresh_scene: bool = False):
        self.fresh_scene, self.envs, self.experts = fresh_scene, {}, {}

    def run(self, job: Job) -> dict:
        if job.task not in self.envs:
            self.envs[job.task] = make_env(job.task)
        key = (job.task, job.noise_scale)
        if key not in self.experts:
            self.experts[key] = ScriptedExpert(self.envs[job.task], noise=GraspNoise.scaled(job.noise_scale))
        r = self.experts[key].run_episode(job.seed, options=dict(reconfigure=True) if self.fresh_scene else None)
        row = dict(task=job.task, noise_scale=job.noise_scale, seed=job.seed, success=bool(r.success[0]),
                   seconds=round(r.seconds, 4), steps=r.steps, ik_failed=bool(r.ik_failed[0]),
                   noise_offset=[round(float(x), 5) for x in r.noise_offset[0]],
                   **{k: _scalar(r.info[k][0]) for k in END_STATE if k in r.info})
        row["cause"] = failure_cause(row)
        if self.fresh_scene:
            row["fresh_scene"] = True
        return row

    def close(self) -> None:
        for env in self.envs.values():
            env.close()
        self.envs, self.experts = {}, {}


def run(jobs_: Sequence[Job], out_dir: Path, progress: bool = True, fresh_scene: bool = False,
        ray: dict | None = None) -> list[dict]:
    """Run the jobs not yet in ``out_dir/episodes.jsonl`` and return every result there.

    ``fresh_scene``: rebuild the scene before each episode, so that its outcome does not depend
    on the episodes run before it in the same process (PhysX keeps state across resets). Rows
    record it, and a folder holds rows of one kind only. ``ray``: run the episodes on Ray workers
    (:func:`~ms_graspcorrect.distributed.run_on_ray`'s options), this process still the
    only one that writes rows.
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
    with open_append(path) as f:
        run_jobs(todo, functools.partial(ExpertRunner, fresh_scene), lambda job, row: append_row(f, row), ray,
                 progress, cell=lambda job: (job.task, job.noise_scale), unit="expert episodes")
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
