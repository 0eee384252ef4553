"""Detection accuracy against the experts' reference grasps, per task and seed.

For each seed: the clean expert closes on its reference grasp and the finger pads' positions are
the reference contacts; the same scene is reset and the noisy expert approaches, and the hand
camera frame W = 10 steps before its grasp is what the detector sees (rgb, depth, segmentation).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.cameras import PRE_GRASP_WINDOW, capture
from ms_graspcorrect.detection.detector import DetectionConfig, GraspDetector
from ms_graspcorrect.detection.geometry import ObjectView
from ms_graspcorrect.detection.segmenters import SimSegmenter
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.grasp_moment import finger_pads
from ms_graspcorrect.jsonl import append_row, group_by, open_append, read_results


def expert_pad_contacts(env, seed: int) -> np.ndarray:
    """(2, 3) world positions of the finger pads once the clean expert has closed on the object."""
    expert = ScriptedExpert(env)
    env.reset(seed=seed)
    expert.reset(seed)
    for _ in range(expert.grasp_step + expert.config.close_steps):
        env.step(expert.act())
    return finger_pads(env)


def pre_grasp_view(env, seed: int, noise: GraspNoise) -> tuple[ObjectView, np.ndarray, np.ndarray]:
    """The noisy expert's hand-camera view W steps before its grasp, its closing axis, the base."""
    expert = ScriptedExpert(env, noise=noise)
    env.reset(seed=seed)
    expert.reset(seed)
    for _ in range(expert.grasp_step - PRE_GRASP_WINDOW):
        env.step(expert.act())
    u = env.unwrapped
    frame = capture(env, ["hand_camera"])["hand_camera"]
    mask = SimSegmenter(u.target_segmentation_id.cpu().numpy()).mask(frame)
    tcp = u.agent.tcp.pose.to_transformation_matrix()[0].cpu().numpy()
    return ObjectView.from_frame(frame, mask), tcp[:3, 1], u.agent.robot.pose.p[0].cpu().numpy()


def contact_errors(pred: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per-contact distances (2,) under the better of the two left/right pairings."""
    direct = np.linalg.norm(pred - ref, axis=1)
    swapped = np.linalg.norm(pred[::-1] - ref, axis=1)
    return direct if direct.sum() <= swapped.sum() else swapped


ABLATIONS = {
    "graspcorrect": DetectionConfig(),
    "no-guided-prompting": DetectionConfig(grasp_guided_prompting=False),
    "no-object-aware-sampling": DetectionConfig(object_aware_sampling=False),
    "pivot": DetectionConfig(grasp_guided_prompting=False, object_aware_sampling=False),
}


def evaluate(tasks, seeds, out: Path, configs: dict[str, DetectionConfig] | None = None,
             noise: GraspNoise | None = None, save_traces: int = 1, progress: bool = True) -> list[dict]:
    """Detect on every task and seed with every config (the paper's Table 3 ablations by default).

    The reference contacts and the pre-grasp view are computed once per seed and shared by all
    configs. Rows are appended to ``out/detections.jsonl`` as they finish; a rerun resumes.
    """
    configs = ABLATIONS if configs is None else configs
    from ms_graspcorrect.tasks import TASK_IDS, V2_TASK_IDS

    unsupported = [t for t in tasks if t not in TASK_IDS + V2_TASK_IDS]
    if unsupported:
        raise ValueError(f"detection evaluation needs a task with a target segmentation id and a description; "
                         f"{unsupported} have none. Available: {', '.join(V2_TASK_IDS + TASK_IDS)}.")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "detections.jsonl"
    done = {(r["task"], r["seed"], r["config"]) for r in read_results(path)}
    noise = GraspNoise() if noise is None else noise
    with open_append(path) as f:
        for task in tasks:
            env = make_env(task)
            todo = [s for s in seeds if any((task, s, name) not in done for name in configs)]
            for k, seed in enumerate(tqdm(todo, desc=task, disable=not progress)):
                ref = expert_pad_contacts(env, seed)
                view, closing, base = pre_grasp_view(env, seed, noise)
                for name, config in configs.items():
                    if (task, seed, name) in done:
                        continue
                    det = GraspDetector(config=config).detect(view, env.unwrapped.task_description[0], closing, base,
                                                              keep_images=k < save_traces)
                    row = dict(task=task, seed=seed, config=name, ok=det.ok, reason=det.reason,
                               seconds=round(det.seconds, 4), vlm_calls=det.vlm_calls)
                    if det.left_world is not None:
                        pred = np.array([det.left_world, det.right_world])
                        errs = contact_errors(pred, ref)
                        row.update(error_3d=errs.round(5).tolist(),
                                   error_xy=contact_errors(pred[:, :2], ref[:, :2]).round(5).tolist(),
                                   ref=ref.round(5).tolist(), pred=pred.round(5).tolist())
                    if k < save_traces:
                        det.save(out / "traces" / f"{task}_seed{seed}_{name}")
                    append_row(f, row)
            env.close()
    return read_results(path)


def summary_table(rows: list[dict]) -> str:
    """Markdown: per task and config, on-object share and contact-error quantiles (mm)."""
    groups = group_by(rows, "task", "config")
    lines = ["| task | config | n | both contacts on object | 3D error median (mm) | p90 | xy error median (mm) | s/detection |",
             "|---|---|---|---|---|---|---|---|"]
    for (task, cfg), rs in groups.items():
        e3 = np.concatenate([r.get("error_3d", [np.nan, np.nan]) for r in rs]) * 1000
        exy = np.concatenate([r.get("error_xy", [np.nan, np.nan]) for r in rs]) * 1000
        on = np.mean([r["ok"] for r in rs])
        lines.append(f"| {task} | {cfg} | {len(rs)} | {100 * on:.0f}% | {np.nanmedian(e3):.1f} | "
                     f"{np.nanpercentile(e3, 90):.1f} | {np.nanmedian(exy):.1f} | {np.mean([r['seconds'] for r in rs]):.2f} |")
    return "\n".join(lines)
