"""The training view of the pair files: images resized for the model, actions, seeds, split.

The goal image is selectable (the hook for the goal-generation stage):

* ``goal="real"``: the clean episode's t(g) hand-camera rgb (``clean/rgb``);
* ``goal="composed"``: a composed goal per pair, read from the chunk's optional ``goal_composed``
  dataset (N, H, W, 3) uint8, or from ``goal_files``: extra HDF5 files with a ``task``
  attribute and datasets ``seed`` (M,) and ``goal_composed`` (M, H, W, 3) uint8, matched by
  (task, seed). A pair with no composed goal is an error naming the chunk.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import torch

from ms_graspcorrect.gcbc.policy import resize_images as _images

from .pairs import PairFileError, find_chunks, read_chunk

GOALS = ("real", "composed")


def _read_goal_files(goal_files: Iterable[Path]) -> dict[tuple[str, int], np.ndarray]:
    out = {}
    for path in map(Path, goal_files):
        try:
            with h5py.File(path, "r") as f:
                task = f.attrs["task"]
                task = task.decode() if isinstance(task, bytes) else str(task)
                seeds, imgs = f["seed"][()], f["goal_composed"][()]
        except (OSError, KeyError) as e:
            raise PairFileError(f"{path}: not a readable composed-goal file (needs attr task, datasets seed and "
                                f"goal_composed): {type(e).__name__}: {e}") from None
        for s, img in zip(seeds, imgs):
            out[(task, int(s))] = img
    return out


@dataclass
class PairDataset:
    """All pairs of ``paths`` (chunk files, task folders or dataset roots) in memory.

    Attributes:
        current_img, goal_img: (N, 3, S, S) uint8 images at ``image_size``.
        current_action, goal_action: (N, 8) float32 a and a* (robot-base frame).
        seeds: (N,) int64; tasks: (N,) task ids; files: the chunks read.
    """

    current_img: torch.Tensor
    goal_img: torch.Tensor
    current_action: torch.Tensor
    goal_action: torch.Tensor
    seeds: np.ndarray
    tasks: np.ndarray
    files: list[str]
    goal: str = "real"

    @classmethod
    def load(cls, paths: Sequence[Path | str] | Path | str, goal: str = "real", image_size: int = 128,
             goal_files: Sequence[Path] | None = None, tasks: Sequence[str] | None = None) -> PairDataset:
        if goal not in GOALS:
            raise ValueError(f"goal must be one of {GOALS}; got {goal!r}")
        if isinstance(paths, (str, Path)):
            paths = [paths]
        extra = _read_goal_files(goal_files) if goal_files else {}
        cur, gl, ca, ga, seeds, task_ids, files = [], [], [], [], [], [], []
        for path in find_chunks(paths):
            d = read_chunk(path, check_all=False)
            task = d["attrs"]["task"]
            if tasks is not None and task not in tasks:
                continue
            files.append(str(path))
            if len(d["seed"]) == 0:
                continue
            if goal == "real":
                g = d["clean/rgb"]
            elif "goal_composed" in d:
                g = d["goal_composed"]
            else:
                missing = [int(s) for s in d["seed"] if (task, int(s)) not in extra]
                if missing:
                    raise PairFileError(f"{path}: goal='composed' but the chunk has no goal_composed dataset and "
                                        f"goal_files give none for seeds {missing}")
                g = np.stack([extra[(task, int(s))] for s in d["seed"]])
            cur.append(_images(d["noisy/rgb"], image_size))
            gl.append(_images(g, image_size))
            ca.append(torch.from_numpy(d["noisy/action"]).float())
            ga.append(torch.from_numpy(d["clean/action"]).float())
            seeds.append(d["seed"].astype(np.int64))
            task_ids += [task] * len(d["seed"])
        if not cur:
            raise PairFileError(f"no pairs in {[str(p) for p in paths]}" + (f" for tasks {list(tasks)}" if tasks else ""))
        return cls(torch.cat(cur), torch.cat(gl), torch.cat(ca), torch.cat(ga), np.concatenate(seeds),
                   np.asarray(task_ids), files, goal)

    def __len__(self) -> int:
        return len(self.seeds)

    def subset(self, idx) -> PairDataset:
        idx = np.asarray(idx, dtype=np.int64)
        t = torch.from_numpy(idx)
        return PairDataset(self.current_img[t], self.goal_img[t], self.current_action[t], self.goal_action[t],
                           self.seeds[idx], self.tasks[idx], self.files, self.goal)

    def split(self, test_every: int = 5) -> tuple[PairDataset, PairDataset]:
        """(train, test) by seed: seed % test_every == test_every - 1 is test; no seed is in both."""
        test = (self.seeds % test_every) == test_every - 1
        return self.subset(np.flatnonzero(~test)), self.subset(np.flatnonzero(test))

    def with_reversed(self) -> PairDataset:
        """Pairs plus the reversed pairs (clean view as current, noisy view as goal)."""
        return PairDataset(torch.cat([self.current_img, self.goal_img]), torch.cat([self.goal_img, self.current_img]),
                           torch.cat([self.current_action, self.goal_action]),
                           torch.cat([self.goal_action, self.current_action]),
                           np.concatenate([self.seeds, self.seeds]), np.concatenate([self.tasks, self.tasks]),
                           self.files, self.goal)
