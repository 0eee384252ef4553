"""Training the GCBC policy: one process or DDP (``torchrun``), exact resume from checkpoints.

Determinism: the batch of step k comes from :class:`torch.utils.data.DistributedSampler`'s
permutation of its epoch, and the augmentation and diffusion noise of step k from a generator
seeded with (seed, rank, k). So a run's state after step k is a function of the checkpoint at
any earlier step, and a resumed run continues exactly (on the deterministic CPU path).

Checkpoints (``<out>/checkpoint.pt``, written to a temporary name and ``os.replace``d by rank
0) hold the weights (with the fitted :class:`ActionNormalizer` inside), the config, the
optimiser and scheduler states, the step, the torch / numpy / python RNG states and the seeds of
the training pairs. ``batch_size`` is global: each of the W ranks takes batch_size / W.

A run folder holds one run: training into a folder with a checkpoint or log is refused unless
``resume`` (continue it; ``<out>/run.json`` must match: :func:`run_identity`) or ``overwrite``
(delete the old run's files, :data:`RUN_FILES`, first).
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DistributedSampler

from ms_graspcorrect.interrupts import TrainingInterrupted, stop_signals  # noqa: F401 (re-exported)
from ms_graspcorrect.jsonl import append_row, open_append
from ms_graspcorrect.run_identity import RunMismatch, describe, write_or_check

from ms_graspcorrect.gcbc.checkpoint import (  # noqa: F401 (re-exported: the trainer's names before the move)
    CHECKPOINT_FORMAT, CHECKPOINT_VERSION, load_policy, policy_from_state, read_checkpoint)
from ms_graspcorrect.gcbc.config import TrainConfig, from_dict, to_dict
from ms_graspcorrect.gcbc.model import GCBCModel

from .augment import augment
from .data import PairDataset

#: The files of a run folder that ``overwrite`` deletes (eval.* are the CLI's held-out evaluation).
RUN_FILES = ("checkpoint.pt", "train_log.jsonl", "config.json", "run.json", "eval.json", "eval.md")
#: A checkpoint is also written once this long has passed since the last (s): an interruption
#: that kills the process outright loses at most this much training.
CHECKPOINT_SECONDS = 25.0


class RunExists(FileExistsError):
    """The run folder already holds a run and neither resume nor overwrite was asked."""


# ------------------------------------------------------------------------------ checkpoints
def lr_scheduler(optimizer, config: TrainConfig):
    """Linear warm-up over ``warmup_steps``, then ``config.lr_schedule``."""
    warm = max(1, config.warmup_steps)
    if config.lr_schedule == "constant":
        return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda k: min(1.0, (k + 1) / warm))
    if config.lr_schedule == "cosine":
        from diffusers.optimization import get_cosine_schedule_with_warmup

        return get_cosine_schedule_with_warmup(optimizer, warm, config.steps)
    raise ValueError(f"lr_schedule must be 'constant' or 'cosine'; got {config.lr_schedule!r}")


def save_checkpoint(path: Path, policy: GCBCModel, optimizer=None, scheduler=None, step: int = 0,
                    extra: dict | None = None) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = dict(format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION, config=to_dict(policy.config),
                 model=policy.state_dict(), step=step,
                 optimizer=optimizer.state_dict() if optimizer is not None else None,
                 scheduler=scheduler.state_dict() if scheduler is not None else None,
                 rng=dict(torch=torch.get_rng_state(), numpy=np.random.get_state(), python=random.getstate()),
                 extra=extra or {})
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


# ------------------------------------------------------------------------------ distributed
@dataclass
class Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str) -> Dist:
    """Join the process group when launched by torchrun (``WORLD_SIZE`` > 1): gloo on CPU, nccl on
    CUDA."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return Dist()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    return Dist(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


class BatchStream:
    """Per-rank batches of a fixed size from the DistributedSampler's epochs, addressable by step."""

    def __init__(self, n: int, batch: int, d: Dist, seed: int):
        self.sampler = DistributedSampler(range(n), num_replicas=d.world, rank=d.rank, shuffle=True, seed=seed)
        self.batch = batch
        self.per_epoch = len(self.sampler)
        self._epoch, self._list = None, None

    def _epoch_list(self, e: int) -> list[int]:
        if self._epoch != e:
            self.sampler.set_epoch(e)
            self._epoch, self._list = e, list(self.sampler)
        return self._list

    def __call__(self, step: int) -> torch.Tensor:
        start, out = step * self.batch, []
        while len(out) < self.batch:
            e, off = divmod(start + len(out), self.per_epoch)
            lst = self._epoch_list(e)
            out += lst[off:off + self.batch - len(out)]
        return torch.tensor(out, dtype=torch.long)


def step_generator(seed: int, rank: int, step: int) -> torch.Generator:
    return torch.Generator().manual_seed((seed * 1_000_003 + rank * 7_919 + step) % (2**63))


# ------------------------------------------------------------------------------ run folder
def run_identity(config: TrainConfig, train_set: PairDataset) -> dict:
    """What a resumed run must share with the folder's run: the config (all but ``steps``) and the
    training data (pairs per task and a digest of the images and actions trained on)."""
    h = hashlib.sha256()
    for t in (train_set.current_img, train_set.goal_img, train_set.current_action, train_set.goal_action):
        h.update(t.contiguous().numpy().tobytes())
    h.update(np.asarray(train_set.seeds, dtype=np.int64).tobytes())
    cfg = {k: v for k, v in to_dict(config).items() if k != "steps"}
    tasks = sorted(set(train_set.tasks.tolist()))
    return dict(config=cfg, data=dict(pairs={t: int((train_set.tasks == t).sum()) for t in tasks},
                                      digest=h.hexdigest()[:16]))


def check_run_folder(out: Path, resume: bool = False, overwrite: bool = False) -> None:
    """Raise :class:`RunExists` when ``out`` holds a run (a checkpoint or log) and neither
    ``resume`` nor ``overwrite`` is asked."""
    if resume and overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    held = [n for n in ("checkpoint.pt", "train_log.jsonl") if (Path(out) / n).exists()]
    if held and not (resume or overwrite):
        raise RunExists(f"{out} already holds a run ({', '.join(held)}); pass --resume to continue it or "
                        f"--overwrite to delete it and start again")


def _prepare_run_folder(out: Path, d: Dist, resume: bool, overwrite: bool) -> None:
    """:func:`check_run_folder`, then with overwrite rank 0 deletes :data:`RUN_FILES` (after every
    rank has looked)."""
    check_run_folder(out, resume, overwrite)
    if d.world > 1:
        dist.barrier()
    if overwrite and d.main:
        for n in RUN_FILES:
            (out / n).unlink(missing_ok=True)
    if d.world > 1:
        dist.barrier()


def _check_identity(out: Path, identity: dict) -> None:
    try:
        write_or_check(out, identity)
    except RunMismatch as e:
        if not e.fields:
            raise
        raise RunMismatch(f"cannot resume {out}: it was trained with another config or data ({describe(e.fields)}); "
                          f"resume with the same settings (only --steps may differ), pass --overwrite, or use "
                          f"another --out", e.fields) from None


def _write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# ------------------------------------------------------------------------------ training
def train(config: TrainConfig, data: PairDataset | list, out: Path, resume: bool = False,
          stop_at: int | None = None, time_limit_s: float | None = None, device: str | None = None,
          progress: bool = True, threads: int | None = None, overwrite: bool = False) -> dict:
    """Train on the training split of ``data`` (a :class:`PairDataset` or pair paths) into ``out``.

    ``resume``: continue from ``out/checkpoint.pt`` when it exists (:class:`RunMismatch` when
    ``out/run.json`` records another identity). ``overwrite``: delete the folder's old run first.
    Without either, a folder holding a run raises :class:`RunExists`. ``stop_at``: stop (with a
    checkpoint) after that step, as an interruption would. ``time_limit_s``: stop (with a
    checkpoint) once training has run that long. Returns a summary (step, seconds, samples/s).
    """
    from tqdm import tqdm

    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    if threads:
        torch.set_num_threads(threads)
    d = init_distributed(device)
    if device.startswith("cuda"):
        device = f"cuda:{d.local_rank}"
    out = Path(out)
    ckpt_path = out / "checkpoint.pt"
    check_run_folder(out, resume, overwrite)
    if not isinstance(data, PairDataset):
        data = PairDataset.load(data, goal=config.goal, image_size=config.model.image_size)
    if data.current_img.shape[-1] != config.model.image_size:
        raise ValueError(f"dataset images are {data.current_img.shape[-1]} px; the config wants "
                         f"{config.model.image_size} (load with image_size={config.model.image_size})")
    if config.goal != data.goal:
        raise ValueError(f"config.goal={config.goal!r} but the dataset was loaded with goal={data.goal!r}")
    train_set, _ = data.split(config.test_every)
    if len(train_set) == 0:
        raise ValueError("no training pairs (every seed fell in the test split)")
    if config.reverse_pairs:
        train_set = train_set.with_reversed()
    if config.batch_size % d.world:
        raise ValueError(f"batch_size {config.batch_size} is not divisible by the world size {d.world}")
    _prepare_run_folder(out, d, resume, overwrite)
    identity = run_identity(config, train_set)
    if d.main and (out / "run.json").exists():
        _check_identity(out, identity)  # names the differing fields, before the checkpoint's own check

    torch.manual_seed(config.seed)
    policy = GCBCModel(config)
    policy.normalizer.fit(train_set.current_action, train_set.goal_action)
    policy.to(device)
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    scheduler = lr_scheduler(optimizer, config)
    start = 0
    if resume and not ckpt_path.exists():
        warnings.warn(f"--resume: {ckpt_path} does not exist; nothing to resume, training starts at step 0", stacklevel=2)
    if resume and ckpt_path.exists():
        state = read_checkpoint(ckpt_path)
        saved = from_dict(state["config"])
        if to_dict(saved) | {"steps": 0} != to_dict(config) | {"steps": 0}:
            raise ValueError(f"{ckpt_path} was trained with another config; resume with the same one "
                             f"(only steps may differ).\n saved: {to_dict(saved)}\n asked: {to_dict(config)}")
        policy.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        start = int(state["step"])
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        random.setstate(state["rng"]["python"])
    model = policy
    if d.world > 1:
        model = torch.nn.parallel.DistributedDataParallel(policy, device_ids=[d.local_rank] if "cuda" in device else None)

    log_path = out / "train_log.jsonl"
    if d.main:
        out.mkdir(parents=True, exist_ok=True)
        _check_identity(out, identity)
        _write_text_atomic(out / "config.json", json.dumps(to_dict(config), indent=1))
    extra = dict(train_seeds={t: sorted(set(int(s) for s in train_set.seeds[train_set.tasks == t]))
                              for t in sorted(set(train_set.tasks))},
                 files=data.files, world_size=d.world)
    stream = BatchStream(len(train_set), config.batch_size // d.world, d, config.seed)
    total = config.steps if stop_at is None else min(config.steps, stop_at)
    policy.train()
    t0, last_t, last_step, step = time.perf_counter(), time.perf_counter(), start, start
    bar = tqdm(total=config.steps, initial=start, desc="train", disable=not (progress and d.main))
    stopped, saved_at = "steps", time.perf_counter()
    # The log is appended to, never rewritten: a resume marks where it took up (the steps after
    # the checkpoint it resumes from are logged again after the mark).
    with open_append(log_path) if d.main else open(os.devnull, "w") as log, stop_signals() as signalled:
        if d.main and start > 0:
            append_row(log, dict(step=start, resumed=True))
        while step < total:
            idx = stream(step)
            g = step_generator(config.seed, d.rank, step)
            cur = train_set.current_img[idx].float().div_(255)
            goal = train_set.goal_img[idx].float().div_(255)
            cur, goal = augment(cur, goal, config.augment, g)
            loss, info = model(cur.to(device), goal.to(device), train_set.current_action[idx].to(device),
                               train_set.goal_action[idx].to(device), generator=g)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if config.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(policy.parameters(), config.grad_clip)
            optimizer.step()
            scheduler.step()
            step += 1
            bar.update(1)
            if d.main and (step % config.log_every == 0 or step == total):
                now = time.perf_counter()
                sps = (step - last_step) * config.batch_size / max(now - last_t, 1e-9)
                append_row(log, dict(step=step, loss=round(float(loss.detach()), 5), **{k: round(v, 5) for k, v in info.items()},
                                     lr=scheduler.get_last_lr()[0], samples_per_s=round(sps, 1),
                                     seconds=round(now - t0, 1)))
                bar.set_postfix(loss=f"{float(loss.detach()):.3f}", sps=f"{sps:.0f}")
                last_t, last_step = now, step
            over_time = time_limit_s is not None and time.perf_counter() - t0 > time_limit_s
            if over_time:
                stopped = "time_limit"
            if d.world > 1:  # every rank stops at the same step
                flag = torch.tensor([float(over_time), float(bool(signalled))])
                dist.all_reduce(flag, op=dist.ReduceOp.MAX)
                over_time = bool(flag[0].item())
                if flag[1].item() and not signalled:
                    signalled.append("SIGTERM")
            if signalled:
                stopped = "signal"
            due = step % config.checkpoint_every == 0 or time.perf_counter() - saved_at >= CHECKPOINT_SECONDS
            if d.main and (due or step == total or over_time or signalled):
                save_checkpoint(ckpt_path, policy, optimizer, scheduler, step, extra)
                saved_at = time.perf_counter()
            if over_time or signalled:
                break
    if signalled:
        bar.close()
        raise TrainingInterrupted(step, ckpt_path, signalled[0])
    bar.close()
    seconds = time.perf_counter() - t0
    if d.world > 1:
        dist.barrier()
    return dict(step=step, start_step=start, seconds=round(seconds, 2), stopped=stopped, train_pairs=len(train_set),
                samples_per_s=round((step - start) * config.batch_size / max(seconds, 1e-9), 1),
                checkpoint=str(ckpt_path), rank=d.rank, world=d.world, policy=policy.eval())
