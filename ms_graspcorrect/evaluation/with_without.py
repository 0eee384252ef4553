"""With/without evaluation of the hook: tasks x policies x conditions x placement seed sets x episodes.

Conditions: :mod:`.conditions`.

With ``blocking`` the hook runs each correction inside the step that triggered it and the loop
steps the policy every call; otherwise (the default) the loop does not step the policy while the
hook corrects. Rows record the mode and their run's identity (:mod:`.identity`: hook config,
prior, checkpoint and policy digests, control mode, version); a resume never serves rows of
another identity, it refuses them.

Episode ``i`` of seed set ``s`` resets with seed ``1000 * s + i`` in every condition, and a noisy
policy draws the same noise for the same seed, so the conditions differ only by the hook. While the
hook executes a correction its env's actions are ignored, so the loop does not step the policy
(policies with an internal clock, like the scripted expert, wait). Rows are appended to
``episodes.jsonl`` as they finish; a rerun resumes; ``ray`` spreads the jobs over Ray workers
(:mod:`.distributed`).
"""

from __future__ import annotations

import functools
import json
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from ms_graspcorrect.correction import CorrectionConfig, GraspCorrect
from ms_graspcorrect.envs import MAX_STEPS, episode_steps, make_env
from ms_graspcorrect.evaluation.conditions import CONDITIONS, GCBC_OVERRIDE_MM, condition_config, hook_for  # noqa: F401
from ms_graspcorrect.distributed import run_jobs
from ms_graspcorrect.jsonl import append_row, open_append, read_results

def run_episode(env, hook: GraspCorrect | None, policy, seed: int, max_steps: int = MAX_STEPS,
                frames: list | None = None, fresh_scene: bool = False, options: dict | None = None) -> dict:
    """One episode: ``max_steps`` steps, or fewer if the policy says it is ``done``. Returns its row
    (success at the last step, whether and when it was successful at some step, and the correction
    if any). ``fresh_scene``: rebuild the scene at
    the reset (ManiSkill's ``reconfigure``), so that no PhysX state carries over from the episodes
    before it; ``options``: more reset options (e.g. ``variation``)."""
    e = hook if hook is not None else env
    options = dict(options or {}, **(dict(reconfigure=True) if fresh_scene else {}))
    obs, _ = e.reset(seed=seed, options=options or None)
    policy.reset(seed)
    records, info, a = [], {}, None
    blocking = hook is not None and hook.config.blocking
    steps, first_success = 0, None
    while steps < max_steps:
        if hook is None or blocking or not hook.correcting.any():
            a = policy.act(obs)  # while the hook corrects, its env ignores the action: resend the last
        obs, _, _, _, info = e.step(a)
        steps += int(info.get("graspcorrect_substeps", 1))
        records += info.get("graspcorrect", [])
        if first_success is None and bool(info["success"][0]):
            first_success = steps
        if frames is not None:
            img = env.render()
            frames.append(img[0].cpu().numpy() if torch.is_tensor(img) else img)
        if getattr(policy, "done", False):
            break
    # ManiSkill's evaluations report both: success at the end, and at some step (``success_once``).
    row = dict(seed=seed, success=bool(info["success"][0]), success_once=first_success is not None,
               first_success_step=first_success)
    final = [r for r in records if r["outcome"] != "pending"]
    if final:
        r = final[-1]
        row.update(outcome=r["outcome"], reason=r["reason"], shift_mm=r["shift_mm"], turn_deg=r["turn_deg"],
                   step=r["step"], seconds=r["seconds"], vlm_calls=r["vlm_calls"],
                   policy_grasp=r.get("policy_grasp"), chosen_grasp=r.get("chosen_grasp"), look_again=r.get("look_again"),
                   perception=r.get("perception"))  # under imperfect sensing: the confidence the gate read
        if r.get("detection_backend"):
            row.update(detection_backend=r["detection_backend"], detection_fallback=r.get("detection_fallback"),
                       vlm_errors=r.get("vlm_errors"))
        # Every grasp's verdict, in order (a task of several grasps has one record per grasp).
        row["grasps"] = [dict(grasp=g.get("grasp", 0), step=g["step"], outcome=g["outcome"], reason=g["reason"],
                              shift_mm=g["shift_mm"], turn_deg=g["turn_deg"]) for g in final]
    elif hook is not None:
        row.update(outcome="interrupted" if records else "not-triggered")
    return row


class EpisodeRunner:
    """Runs evaluation jobs ``(task, policy, condition, seed set, episode)`` one after another,
    keeping the env of the present task with its hooks and policies (a new task closes them), so
    that no episode pays for a scene's or a renderer's start."""

    def __init__(self, policy_dir: str = "results/policies", checkpoint: str | None = None,
                 control_mode: str = "pd_joint_pos", selector=None, fresh_scene: bool = False, hook=None):
        self.policy_dir, self.checkpoint, self.control_mode, self.hook = policy_dir, checkpoint, control_mode, hook
        self.selector, self.fresh_scene = selector, fresh_scene
        self.task, self.env, self.hooks, self.policies = None, None, {}, {}

    def run(self, job: tuple) -> dict:
        """The row of one episode (:func:`run_episode`'s)."""
        from ms_graspcorrect.baselines.policies import load_policy

        task, pol, cond, s, i = job
        if task != self.task:
            self.close()
            self.task = task
            self.env = make_env(task, max_episode_steps=episode_steps(task), control_mode=self.control_mode)
        if cond not in self.hooks:
            self.hooks[cond] = hook_for(self.env, cond, self.checkpoint, selector=self.selector, base=self.hook)
        if pol not in self.policies:
            self.policies[pol] = load_policy(pol, self.env, task, self.policy_dir)
        return run_episode(self.env, self.hooks[cond], self.policies[pol], seed=1000 * s + i,
                           max_steps=episode_steps(task), fresh_scene=self.fresh_scene)

    def close(self) -> None:
        for hook in self.hooks.values():
            if hook is not None:
                hook.release()
        if self.env is not None:
            self.env.close()
        self.task, self.env, self.hooks, self.policies = None, None, {}, {}


def jobs(tasks, policies, conditions, seed_sets, episodes, first_seed_set: int = 0):
    return [(t, p, c, s, i) for t in tasks for p in policies for c in conditions
            for s in range(first_seed_set, first_seed_set + seed_sets) for i in range(episodes)]


def evaluate(tasks, policies, conditions, out: Path, seed_sets: int = 3, episodes: int = 10,
             policy_dir: str = "results/policies", checkpoint: str | None = None,
             control_mode: str = "pd_joint_pos", first_seed_set: int = 0, progress: bool = True,
             blocking: bool = False, selector=None, fresh_scene: bool = False, ray: dict | None = None,
             grasp_prior: str | None = None, hook=None) -> list[dict]:
    """Run the jobs not yet on disk (see the module docstring) and return this run's rows;
    ``hook``: the :class:`~ms_graspcorrect.correction.CorrectionConfig` every hooked condition
    starts from (default: the hook's defaults; it is part of each row's run identity), which
    ``blocking`` and ``grasp_prior`` (a prior file or folder) set too, and which is all that
    travels from here to the hooks;
    ``selector``: a VLM selector for every hook's detector (default: offline); ``fresh_scene``:
    rebuild the scene at every reset (see :func:`run_episode`); ``ray``: run the episodes on Ray
    workers (:func:`~ms_graspcorrect.distributed.run_on_ray`'s options, e.g.
    ``{"address": None, "workers": 2}``), this process still the only one that writes rows."""
    from ms_graspcorrect.evaluation.checks import check_evaluation
    from ms_graspcorrect.evaluation.identity import check_resume, identity_hash, job_identity, remember

    # Every input checked before anything is built or written (:mod:`.checks`).
    check_evaluation(tasks, policies, conditions, seed_sets, episodes, first_seed_set, control_mode, checkpoint,
                     policy_dir, grasp_prior)
    hook = hook or CorrectionConfig()
    hook = replace(hook, blocking=blocking or hook.blocking,
                   grasp_prior=hook.grasp_prior if grasp_prior is None else str(grasp_prior))
    path = out / "episodes.jsonl"
    mode = "blocking" if hook.blocking else "waiting"
    wanted = jobs(tasks, policies, conditions, seed_sets, episodes, first_seed_set)
    vlm = None if selector is None else selector.name
    idents = {(t, p, c): job_identity(t, p, c, control_mode, policy_dir, checkpoint, vlm=vlm, base=hook)
              for t in tasks for p in policies for c in conditions}
    if fresh_scene:
        for ident in idents.values():
            ident["fresh_scene"] = True
    hashes = {job: identity_hash(ident) for job, ident in idents.items()}
    on_disk: dict[tuple, set] = defaultdict(set)
    for r in read_results(path):
        on_disk[row_key(r)].add(r.get("run"))
    # A refused run writes nothing: the identities are stored only once the resume is accepted.
    check_resume(out, on_disk, {j: hashes[j[:3]] for j in wanted}, {hashes[k]: v for k, v in idents.items()})
    out.mkdir(parents=True, exist_ok=True)
    for ident in idents.values():
        remember(out, ident)
    done = {j for j in wanted if hashes[j[:3]] in on_disk.get(j, ())}
    todo = [j for j in wanted if j not in done]
    settings = dict(policy_dir=policy_dir, checkpoint=checkpoint, control_mode=control_mode, selector=selector,
                    fresh_scene=fresh_scene, hook=hook)
    with open_append(path) as f:
        def write(job: tuple, row: dict) -> None:  # the only writer of episodes.jsonl
            task, pol, cond, s, i = job
            append_row(f, dict(task=task, policy=pol, condition=cond, seed_set=s, episode=i, mode=mode,
                               run=hashes[(task, pol, cond)], **row))

        if ray is not None:  # workers may run elsewhere: the folders as this process sees them
            settings.update(policy_dir=str(Path(policy_dir).resolve()),
                            checkpoint=None if checkpoint is None else str(Path(checkpoint).resolve()),
                            hook=hook if grasp_prior is None else replace(hook, grasp_prior=str(Path(grasp_prior).resolve())))
        run_jobs(todo, functools.partial(EpisodeRunner, **settings), write, ray, progress)
    # Rows of other runs sharing the file (more episodes, other tasks, another identity) stay out;
    # one row per job (two runs that raced on one folder may have written a twin).
    wanted = set(wanted)
    return distinct_rows(r for r in read_results(path) if row_key(r) in wanted and r.get("run") == hashes[row_key(r)[:3]])


def row_key(r: dict) -> tuple:
    """A row's job: (task, policy, condition, seed set, episode)."""
    return r["task"], r["policy"], r["condition"], r["seed_set"], r["episode"]


def distinct_rows(rows) -> list[dict]:
    """One row per job, the first (two runs that raced on one folder, or a copied file, may hold a
    twin): what every summary counts, live or ``--summarize-only``."""
    out: dict[tuple, dict] = {}
    for r in rows:
        out.setdefault(row_key(r), r)
    return list(out.values())


def summarize(rows: list[dict]) -> dict:
    """Success rate per (task, policy, condition): per seed set, mean and std over seed sets; and
    ``once_mean``, the rate of episodes successful at some step, where every row records it."""
    per, once = defaultdict(lambda: defaultdict(list)), defaultdict(lambda: defaultdict(list))
    for r in rows:
        per[(r["task"], r["policy"], r["condition"])][r["seed_set"]].append(r["success"])
        once[(r["task"], r["policy"], r["condition"])][r["seed_set"]].append(r.get("success_once"))
    out = {}
    for key, sets in per.items():
        rates = [100 * float(np.mean(v)) for _, v in sorted(sets.items())]
        out["|".join(key)] = dict(task=key[0], policy=key[1], condition=key[2], rates=rates,
                                  mean=float(np.mean(rates)), std=float(np.std(rates)),
                                  episodes=int(sum(len(v) for v in sets.values())))
        if all(None not in v for v in once[key].values()):  # as ``mean``: over the seed sets' rates
            out["|".join(key)]["once_mean"] = float(np.mean([100 * np.mean(v) for _, v in sorted(once[key].items())]))
    return out


def once_table(summary: dict) -> str:
    """Success at the end against success at some step, where the rows record both."""
    keys = sorted((k for k, v in summary.items() if "once_mean" in v), key=lambda k: (_task_order(k.split("|")[0]), k))
    lines = ["| task | policy | condition | success at the end | success at some step |", "|---|---|---|---|---|"]
    lines += [f"| {summary[k]['task']} | {summary[k]['policy']} | {summary[k]['condition']} | {summary[k]['mean']:.1f} | "
              f"{summary[k]['once_mean']:.1f} |" for k in keys]
    return "\n".join(lines) if keys else ""


def transitions(rows: list[dict], key: str = "success") -> dict:
    """Per (task, policy, condition other than ``without``): how each episode moved against the
    same episode without the hook: failure->success, success->failure, and both unchanged.
    ``key``: ``success`` (at the end) or ``success_once`` (rows without it are left out)."""
    rows = [r for r in rows if key in r]
    base = {(r["task"], r["policy"], r["seed_set"], r["episode"]): r[key] for r in rows if r["condition"] == "without"}
    out = defaultdict(lambda: {"F->S": 0, "S->F": 0, "S->S": 0, "F->F": 0})
    for r in rows:
        k = (r["task"], r["policy"], r["seed_set"], r["episode"])
        if r["condition"] == "without" or k not in base:
            continue
        out["|".join((r["task"], r["policy"], r["condition"]))][f"{'SF'[not base[k]]}->{'SF'[not r[key]]}"] += 1
    return dict(out)


def transitions_table(trans: dict) -> str:
    lines = ["| task | policy | condition | failure -> success | success -> failure | kept success | kept failure |",
             "|---|---|---|---|---|---|---|"]
    for key in sorted(trans, key=lambda k: (_task_order(k.split("|")[0]), k)):
        t, p, c = key.split("|")
        v = trans[key]
        lines.append(f"| {t} | {p} | {c} | {v['F->S']} | {v['S->F']} | {v['S->S']} | {v['F->F']} |")
    return "\n".join(lines)


def grasp_counts(rows: list[dict]) -> dict:
    """Per (task, policy, condition) and grasp index (the hook's count of grasp moments in the
    episode, 0 first: a grasp the trigger did not see shifts the later ones): how many grasps the
    hook saw, and how many it corrected."""
    out: dict = defaultdict(lambda: defaultdict(lambda: {"seen": 0, "corrected": 0}))
    for r in rows:
        for g in r.get("grasps", []):
            cell = out["|".join((r["task"], r["policy"], r["condition"]))][int(g["grasp"])]
            cell["seen"] += 1
            cell["corrected"] += g["outcome"] == "corrected"
    return {k: dict(sorted(v.items())) for k, v in out.items()}


def grasp_counts_table(counts: dict) -> str:
    lines = ["| task | policy | condition | corrected / seen, per grasp (1st, 2nd, ...) |", "|---|---|---|---|"]
    for key in sorted(counts, key=lambda k: (_task_order(k.split("|")[0]), k)):
        t, p, c = key.split("|")
        lines.append(f"| {t} | {p} | {c} | " + ", ".join(f"{v['corrected']}/{v['seen']}" for v in counts[key].values()) + " |")
    return "\n".join(lines)


def table_1(summary: dict, conditions=CONDITIONS) -> str:
    """Markdown in the paper's Table 1 form: rows policy x condition, columns tasks + average."""
    tasks = sorted({v["task"] for v in summary.values()}, key=_task_order)
    policies = sorted({v["policy"] for v in summary.values()})
    lines = ["| policy | condition | " + " | ".join(t.removesuffix("-v1") for t in tasks) + " | average |",
             "|---|---|" + "---|" * (len(tasks) + 1)]
    for pol in policies:
        for cond in conditions:
            cells, means = [], []
            for t in tasks:
                v = summary.get(f"{t}|{pol}|{cond}")
                cells.append("" if v is None else f"{v['mean']:.1f} ± {v['std']:.1f}")
                if v is not None:
                    means.append(v["mean"])
            if any(cells):
                avg = f"{np.mean(means):.1f}" if len(means) == len(tasks) else ""
                lines.append(f"| {pol} | {cond} | " + " | ".join(cells) + f" | {avg} |")
        gaps = []
        for t in tasks:
            w, wo, o = (summary.get(f"{t}|{pol}|{c}") for c in ("with", "without", "oracle"))
            if w and wo and o and o["mean"] > wo["mean"]:
                gaps.append((w["mean"] - wo["mean"]) / (o["mean"] - wo["mean"]))
        if gaps:
            lines.append(f"| {pol} | gap closed (with - without) / (oracle - without), mean over tasks | "
                         + " | ".join("" for _ in tasks) + f" | {np.mean(gaps):.2f} |")
        avg = {c: [summary[f"{t}|{pol}|{c}"]["mean"] for t in tasks if f"{t}|{pol}|{c}" in summary]
               for c in ("with", "without", "oracle")}
        if all(len(v) == len(tasks) for v in avg.values()) and np.mean(avg["oracle"]) > np.mean(avg["without"]):
            ratio = (np.mean(avg["with"]) - np.mean(avg["without"])) / (np.mean(avg["oracle"]) - np.mean(avg["without"]))
            lines.append(f"| {pol} | gap closed, on the averages | " + " | ".join("" for _ in tasks) + f" | {ratio:.2f} |")
    return "\n".join(lines)


def _task_order(t: str) -> tuple:
    from ms_graspcorrect.envs import STOCK_TASK_IDS
    from ms_graspcorrect.tasks import TASK_IDS, V2_TASK_IDS

    order = list(TASK_IDS) + list(V2_TASK_IDS) + list(STOCK_TASK_IDS)
    return (order.index(t) if t in order else len(order), t)


def write_summary(rows: list[dict], out: Path, conditions=CONDITIONS) -> str:
    rows = distinct_rows(rows)
    summary = summarize(rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    with (out / "summary.csv").open("w") as f:
        f.write("task,policy,condition,episodes,mean,std,rates\n")
        for v in summary.values():
            f.write(f"{v['task']},{v['policy']},{v['condition']},{v['episodes']},{v['mean']:.2f},{v['std']:.2f},"
                    f"{' '.join(f'{r:.1f}' for r in v['rates'])}\n")
    present = list(dict.fromkeys(r["condition"] for r in rows))  # every condition in the rows, first seen first
    conds = [c for c in conditions if c in present] + [c for c in present if c not in conditions]
    trans = transitions(rows)
    (out / "transitions.json").write_text(json.dumps(trans, indent=1))
    table = table_1(summary, conds) + "\n\nPer episode, against the same episode without the hook:\n\n" + transitions_table(trans)
    once_rates = once_table(summary)
    if once_rates:
        table += "\n\nSuccess at the end (the rows above) and at some step (ManiSkill's `success_once`):\n\n" + once_rates
        once = transitions(rows, "success_once")
        if once:
            table += "\n\nPer episode, success at some step against the same episode without the hook:\n\n" + transitions_table(once)
    counts = grasp_counts(rows)
    if counts:
        (out / "grasps.json").write_text(json.dumps(counts, indent=1))
        table += "\n\nThe hook's verdicts per grasp of the episode:\n\n" + grasp_counts_table(counts)
    (out / "summary.md").write_text(table + "\n")
    return table


def record_video(task: str, policy_spec: str, condition: str, seed: int, path: Path, policy_dir: str = "results/policies",
                 fps: int = 20, checkpoint: str | None = None, grasp_prior: str | None = None, base=None) -> dict:
    """An mp4 of one episode from the env's render camera (rendering every step: slow, ~0.3 s a frame)."""
    import imageio.v2 as imageio

    from ms_graspcorrect.baselines.policies import load_policy

    env = make_env(task, render=True, max_episode_steps=episode_steps(task))
    hook = hook_for(env, condition, checkpoint, grasp_prior=grasp_prior, base=base)
    frames: list = []
    row = run_episode(env, hook, load_policy(policy_spec, env, task, policy_dir), seed, max_steps=episode_steps(task),
                      frames=frames)
    env.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, [np.asarray(f, dtype=np.uint8) for f in frames], fps=fps)
    return row
