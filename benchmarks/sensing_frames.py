"""How far the object's frame is off under realistic sensing, on the frames the hook really sees.

Runs a task's episodes (the noisy expert, the hook with realistic sensing, fresh scenes), keeps
every exact hand-camera frame the hook rendered, then fits each object's frame on each
(``ObjectFrame.from_model``; on InsertPeg-v2 the ring's, elsewhere every object's seen over
100 px) exact and through ``--draws`` fresh noise draws, and prints the error of its extents
(mm, along its two axes) and how often its shape class changed:

    python benchmarks/sensing_frames.py --seeds 0 5 9 --draws 4
    python benchmarks/sensing_frames.py --task PlaceCups-v1 --seeds 0 1 2 --draws 3

Rows: the noisy frame as the sensor gives it (no repair), repaired (perception_repair), and
repaired with the robust frame fit (the hook's default under realistic sensing: a rim refused on
a ragged square). docs/sensing.md
quotes its numbers.
"""

from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import replace

import numpy as np

from ms_graspcorrect.correction import seeing
from ms_graspcorrect.correction.object_frame import ObjectFrame
from ms_graspcorrect.correction.stability import ObjectModel
from ms_graspcorrect.detection.geometry import ObjectView
from ms_graspcorrect.evaluation.with_without import EpisodeRunner
from ms_graspcorrect.grasp_moment import robot_segmentation_ids
from ms_graspcorrect.perception_repair import PerceptionConfig, repair_frame
from ms_graspcorrect.sensing import SensingConfig, Sensor, ground_segmentation_ids

def hook_frames(task: str, seeds: list[int]) -> tuple[list, list, list, list]:
    """The exact frames the hook rendered on ``seeds`` (seed set 0), the robot's and the ground's
    ids, and the objects' segmentation ids (InsertPeg-v2: the ring's alone; else every actor's)."""
    frames, see = [], seeing.HookEyes.see

    def spy(self, frame, aside=False):
        if frame is not None:
            frames.append(frame)
        return see(self, frame, aside=aside)

    seeing.HookEyes.see = spy
    runner = EpisodeRunner(fresh_scene=True)
    try:
        for i in seeds:
            runner.run((task, "expert", "with-realistic", 0, i))
        u = runner.env.unwrapped
        robot, ground = list(robot_segmentation_ids(runner.env)), list(ground_segmentation_ids(runner.env))
        names = {k: getattr(o, "name", "") for k, o in u.segmentation_id_map.items()}
        objects = [k for k, n in names.items() if (n == "square_ring" if task == "InsertPeg-v2" else k not in robot + ground)]
        return frames, robot, ground, objects
    finally:
        seeing.HookEyes.see = see
        runner.close()


def fit(frame, target: int, robot: list, robust: bool | None = None, min_pixels: int = 30):
    mask = frame.segmentation[0] == target
    if mask.sum() < min_pixels:
        return None
    model = ObjectModel.from_view(ObjectView.from_frame(frame, mask), occluder=np.isin(frame.segmentation[0], robot),
                                  layer_z=0.01)
    if len(model.points) < 20:
        return None
    return ObjectFrame.from_model(model if robust is None else replace(model, robust=robust))


def _shape(frame) -> str:
    if frame.circle:
        return "mug" if frame.period_deg == 180.0 else "circle"
    return {None: "round", 90.0: "square", 180.0: "long"}[frame.period_deg]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="InsertPeg-v2")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 5, 9])
    ap.add_argument("--draws", type=int, default=4)
    args = ap.parse_args()
    frames, robot, ground, objects = hook_frames(args.task, args.seeds)
    min_pixels = 30 if args.task == "InsertPeg-v2" else 100
    rows = {"noisy, not repaired": [], "repaired, exact frame fit": [], "repaired, robust frame fit (default)": []}
    shape = {k: Counter() for k in rows}
    for k, raw in enumerate(frames):
        for target in objects:
            exact = fit(raw, target, robot, min_pixels=min_pixels)
            if exact is None:
                continue
            for d in range(args.draws):
                sensor = Sensor(SensingConfig(mode="realistic"), robot, ground)
                sensor.reset(100 * k + d)
                noisy = sensor.see(raw)
                repaired = repair_frame(noisy, robot, PerceptionConfig(), ground)
                fits = (fit(noisy, target, robot), fit(repaired, target, robot, robust=False), fit(repaired, target, robot))
                for name, f in zip(rows, fits):
                    if f is None:
                        continue
                    rows[name].append((f.extents - exact.extents) * 1000)
                    if (f.circle, f.period_deg) != (exact.circle, exact.period_deg):
                        shape[name][f"{_shape(exact)} -> {_shape(f)}"] += 1
    print(f"{args.task}, seeds {args.seeds}: {len(frames)} hook frames, {args.draws} draws each; "
          "extents error (mm) against the exact frame's")
    print("| frames | n | mean (major, minor) | 90th pct of abs | shape class changed |")
    print("|---|---|---|---|---|")
    for name, e in rows.items():
        e = np.array(e)
        changed = ", ".join(f"{n} {t}" for t, n in shape[name].most_common())
        print(f"| {name} | {len(e)} | {e.mean(0).round(1).tolist()} | {np.percentile(np.abs(e), 90, 0).round(1).tolist()} | "
              f"{sum(shape[name].values())} ({changed or 'none'}) |")


if __name__ == "__main__":
    main()
