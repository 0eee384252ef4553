"""What an evaluation row depends on beyond its key (task, policy, condition, seed set, episode).

Each row carries ``run``: a short hash of its job's identity, and ``<out>/runs/<hash>.json``
holds the identity itself (written once, atomically, so runs sharing ``--out`` never race):

- the package version and the envs' control mode;
- the policy spec and, when it names a file (keyframe, BC, TorchScript), that file's digest;
- for a hooked condition, the hook's whole config (blocking or not included), the digest of the
  grasp prior it resolves for the task, the detection config of an ablation, the GCBC
  checkpoint's digest and the VLM (model and URL; never the key) or none.

A resume counts a job done only when a row with its key *and* its hash exists. When rows with its
key exist under another identity, the run is refused before any episode, naming the fields that
differ: rerun into another ``--out``, or delete those rows.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from ms_graspcorrect.baselines.policies import policy_file
from ms_graspcorrect.correction.grasp_prior import resolve_prior
from ms_graspcorrect.envs import task_grasps
from ms_graspcorrect.run_identity import RunMismatch, bytes_digest, differences, file_digest, package_version, write_new


def job_identity(task: str, policy: str, condition: str, control_mode: str, policy_dir: str | Path,
                 checkpoint: str | None = None, blocking: bool = False, vlm: str | None = None,
                 grasp_prior: str | None = None, base=None) -> dict:
    """The identity of a (task, policy, condition) job (see the module docstring)."""
    from ms_graspcorrect.evaluation.conditions import condition_config

    ident: dict = dict(version=package_version(), control_mode=control_mode, policy=policy)
    pfile = policy_file(policy, task, policy_dir)
    if pfile is not None:
        ident["policy_file"] = file_digest(pfile) if pfile.is_file() else f"missing: {pfile}"
    cfg = condition_config(condition, checkpoint, blocking=blocking, grasp_prior=grasp_prior, base=base)
    if cfg is not None:  # the tree holds the detection config (an ablation's too)
        hook = {k: v for k, v in asdict(cfg).items() if k not in ("log_dir", "max_log_mb", "rerun_path", "keep_images", "grasp_prior")}
        prior = resolve_prior(cfg.grasp_prior, task)
        hook["grasp_prior"] = None if prior is None else bytes_digest(json.dumps(asdict(prior), sort_keys=True).encode())
        if cfg.route == "gcbc":
            from ms_graspcorrect.weights import default_gcbc_checkpoint

            hook["checkpoint"] = file_digest(cfg.checkpoint or default_gcbc_checkpoint())
        hook["vlm"] = vlm  # the selector's name (model @ URL), never its key
        if hook["max_corrections"] is None:  # the effective limit: a single-grasp task's stays 1
            hook["max_corrections"] = 1 if task_grasps(task) == 1 else f"the task's grasps (up to {task_grasps(task)})"
        ident["hook"] = hook
    return ident


def identity_hash(ident: dict) -> str:
    return bytes_digest(json.dumps(ident, sort_keys=True, default=str).encode())


def remember(out: Path, ident: dict) -> str:
    """Store ``ident`` under ``out/runs/`` (once) and return its hash."""
    h = identity_hash(ident)
    path = out / "runs" / f"{h}.json"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        write_new(path, json.loads(json.dumps(ident, default=str)))  # once: a run racing us writes the same
    return h


def recalled(out: Path, h: str | None) -> dict | None:
    path = out / "runs" / f"{h}.json"
    return json.loads(path.read_text()) if h and path.is_file() else None


def check_resume(out: Path, rows_by_key: dict[tuple, set], wanted: dict[tuple, str], idents: dict[str, dict]) -> None:
    """Refuse (``RunMismatch``) when a wanted job's key has rows only under other identities.

    ``rows_by_key``: key -> the ``run`` hashes of its rows on disk (``None`` for rows written
    before run identities); ``wanted``: key -> the hash this run would write; ``idents``: hash ->
    identity."""
    for key, h in wanted.items():
        have = rows_by_key.get(key)
        if not have or h in have:
            continue
        old_h = next(iter(sorted(have, key=str)))
        old = recalled(out, old_h)
        if old is None:
            fields = "unknown: the rows were written before runs recorded their identity"
        else:
            fields = "; ".join(f"{k}: {v_old!r} -> {v_new!r}" for k, v_old, v_new in differences(old, idents[h]))
        task, policy, condition = key[:3]
        raise RunMismatch(f"{out / 'episodes.jsonl'} already holds {task} / {policy} / {condition} rows of another run "
                          f"({fields}). Use another --out, or delete those rows to rerun them.")
