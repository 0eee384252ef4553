"""Composed goal images for stored grasp pairs (the goal-generation stage on the pair files).

    python -m ms_graspcorrect.training.compose_goals --data data/pairs --out data/goals

For each pair, :class:`~ms_graspcorrect.goal.GoalComposer` builds o*_t(g) from the noisy frames at
t(g) and t(g) - W and the reference contacts (the clean pads at t(g), as far apart as once closed:
:func:`ms_graspcorrect.evaluation.goal.reference_grasp_pads`). Writes one goal file per task,
``<out>/<task>_goals.h5`` (attr ``task``; datasets ``seed``, ``goal_composed``, ``ok``), which
``PairDataset.load(..., goal="composed", goal_files=[...])`` reads. A pair with no goal (the checks
refuse it) keeps its current image as the goal and ``ok`` false, so the counts stay aligned.
``--contacts detected`` composes from the offline detector's contacts instead, as the hook does.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import h5py
import numpy as np
from tqdm import tqdm

from ms_graspcorrect.cameras import CameraFrame
from ms_graspcorrect.goal import GoalComposer, GoalConfig
from ms_graspcorrect.evaluation.goal import reference_grasp_pads

from .pairs import find_chunks, read_chunk


def _frame(d: dict, prefix: str, k: int) -> CameraFrame:
    f = lambda name: d[f"{prefix}/{name}"][k]  # noqa: E731
    return CameraFrame(f("rgb"), f("depth"), f("segmentation"), f("intrinsic"), f("extrinsic"), None)


def compose_chunk(d: dict, composer: GoalComposer, detector=None) -> tuple[np.ndarray, np.ndarray]:
    """(N, H, W, 3) goals and (N,) ok flags for one chunk read by :func:`read_chunk`, from the
    reference contacts, or from ``detector``'s on o_t(g)-W (the goals the hook gives GCBC)."""
    from .geometric_baseline import detect_contacts

    robot = d["robot_segmentation_ids"]
    goals, ok = [], []
    for k in range(len(d["seed"])):
        target = int(d["target_segmentation_id"][k])
        frame, pre = _frame(d, "noisy", k), _frame(d, "noisy/pre", k)
        if detector is None:
            contacts = reference_grasp_pads(d["clean/tcp_world"][k].astype(np.float64), d["clean/contacts"][k])
        else:
            contacts = detect_contacts(d, k, detector)[0]
            if contacts is None:  # no detection: no goal (the hook keeps the policy's grasp)
                goals.append(frame.rgb)
                ok.append(False)
                continue
        goal = composer.compose(frame, contacts, d["noisy/tcp_world"][k], frame.segmentation == target,
                                np.isin(frame.segmentation, robot), pre_frame=pre,
                                pre_object_mask=pre.segmentation == target)
        goals.append(goal.rgb if goal.ok else frame.rgb)
        ok.append(goal.ok)
    return np.stack(goals), np.asarray(ok)


def compose_all(data: Path, out: Path, config: GoalConfig | None = None, progress: bool = True,
                contacts: str = "reference") -> dict[str, Path]:
    """One goal file per task under ``out``; ``contacts``: "reference" (the clean expert's: the
    training goals) or "detected" (the offline detector's on o_t(g)-W: the hook's goals)."""
    from ms_graspcorrect.detection.detector import GraspDetector

    composer = GoalComposer(config)
    detector = GraspDetector() if contacts == "detected" else None
    per_task: dict[str, list] = {}
    for path in tqdm(find_chunks([data]), desc="compose goals", disable=not progress):
        d = read_chunk(path)
        goals, ok = compose_chunk(d, composer, detector)
        per_task.setdefault(d["attrs"]["task"], []).append((d["seed"], goals, ok))
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for task, parts in per_task.items():
        path = out / f"{task}_goals.h5"
        tmp = path.with_name(f".{path.name}.tmp")
        with h5py.File(tmp, "w") as f:
            f.attrs["task"] = task
            f["seed"] = np.concatenate([p[0] for p in parts]).astype(np.int64)
            f.create_dataset("goal_composed", data=np.concatenate([p[1] for p in parts]), compression="gzip",
                             compression_opts=1)
            f["ok"] = np.concatenate([p[2] for p in parts])
        os.replace(tmp, path)
        written[task] = path
    return written


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--max-contact-distance", type=float, default=GoalConfig.max_contact_distance,
                    help="refuse a goal whose reference contact is further than this (m) from every object point "
                         "seen; the pairs' contacts are the clean expert's, so a larger bound (0.05) keeps goals "
                         "whose contact the fingers hide (PegInsertionSide-v1: 77 of 198 at 0.02, 198 at 0.05)")
    ap.add_argument("--contacts", choices=("reference", "detected"), default="reference",
                    help="reference: the clean expert's contacts (training goals); detected: the offline detector's "
                         "on o_t(g)-W, as the hook composes them (to test a policy on the goals it gets in closed loop)")
    args = ap.parse_args(argv)
    config = GoalConfig(max_contact_distance=args.max_contact_distance)
    for task, path in compose_all(args.data, args.out, config, contacts=args.contacts).items():
        with h5py.File(path, "r") as f:
            print(f"{task}: {int(f['ok'][()].sum())}/{len(f['ok'])} goals composed -> {path}")


if __name__ == "__main__":
    main()
