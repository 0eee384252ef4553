"""Pictures: annotated camera views of a task, for docs and for eyeballing a run."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.cameras import PRE_GRASP_WINDOW, capture
from ms_graspcorrect.envs import make_env


def overlay_mask(rgb: np.ndarray, mask: np.ndarray, color=(0, 255, 255), alpha: float = 0.45) -> np.ndarray:
    """``rgb`` (H, W, 3) with ``mask`` (H, W) tinted and outlined in ``color``."""
    out = rgb.copy()
    m = mask.astype(bool)
    out[m] = ((1 - alpha) * out[m] + alpha * np.array(color)).astype(np.uint8)
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, color, 1)
    return out


def titled(img: np.ndarray, title: str, size: int = 256) -> np.ndarray:
    """``img`` resized to ``size`` x ``size`` with a caption bar above it."""
    img = cv2.resize(img, (size, size), interpolation=cv2.INTER_NEAREST if img.shape[0] < size else cv2.INTER_AREA)
    bar = np.full((22, size, 3), 255, np.uint8)
    cv2.putText(bar, title, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], 0)


def hstack(images: Sequence[np.ndarray], pad: int = 4) -> np.ndarray:
    h = max(i.shape[0] for i in images)
    cols = []
    for i in images:
        cols += [np.pad(i, ((0, h - i.shape[0]), (0, 0), (0, 0)), constant_values=255), np.full((h, pad, 3), 255, np.uint8)]
    return np.concatenate(cols[:-1], 1)


def banner(img: np.ndarray, text: str) -> np.ndarray:
    bar = np.full((28, img.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], 0)


def task_figure(task: str, seed: int = 0, noise: GraspNoise | None = None, final: bool = False,
                options: dict | None = None) -> np.ndarray:
    """A row of views of ``task``: the scene, the hand camera W steps before the grasp and at
    the grasp, and the fixed top camera at reset (before the arm occludes it) with the grasp
    target's segmentation mask; with ``final``, also the scene once the expert has finished.

    Runs the scripted expert in a state-only env and renders only these frames; ``options``: the
    reset's (e.g. ``{"variation": "3"}``).
    """
    env = make_env(task, render=True)
    try:
        expert = ScriptedExpert(env, noise=noise)
        env.reset(seed=seed, options=options)
        expert.reset(seed)
        u = env.unwrapped
        target_id = int(u.target_segmentation_id[0]) if hasattr(u, "target_segmentation_id") else None
        frames = {"reset": capture(env, ["top_camera"])} if "top_camera" in u.scene.sensors else {}
        for t in range(expert.grasp_step + 1):
            if t == expert.grasp_step - PRE_GRASP_WINDOW:
                frames["pre"] = capture(env)
                frames["scene"] = env.render()[0].cpu().numpy()
            if t == expert.grasp_step:
                frames["grasp"] = capture(env)
            env.step(expert.act())
        def masked(frame):
            rgb = frame.rgb[0]
            return rgb if target_id is None else overlay_mask(rgb, frame.segmentation[0] == target_id)

        views = [
            titled(frames["scene"], "scene (render camera)"),
            titled(masked(frames["pre"]["hand_camera"]), f"hand camera t(g)-{PRE_GRASP_WINDOW} + mask"),
            titled(frames["grasp"]["hand_camera"].rgb[0], "hand camera at t(g)"),
        ]
        if "reset" in frames:
            views.append(titled(masked(frames["reset"]["top_camera"]), "top camera at reset + mask"))
        if final:
            while not expert.finished:
                _, _, _, _, info = env.step(expert.act())
            views.append(titled(env.render()[0].cpu().numpy(), f"the end: success {bool(info['success'][0])}"))
        row = hstack(views)
        desc = u.task_description[0] if hasattr(u, "task_description") else task
        return banner(row, f'{task}  seed {seed}:  "{desc}"')
    finally:
        env.close()


def save_png(path, img: np.ndarray) -> None:
    if not cv2.imwrite(str(path), img[:, :, ::-1]):
        raise OSError(f"could not write {path}")


def detection_rounds_figure(detections: dict, size: int = 200) -> np.ndarray:
    """Rows of annotated VQA rounds (as the paper's Figure 3): one row per named detection, columns
    the left jaw's rounds and the right jaw's last round (left contact in red)."""
    rows = []
    for name, det in detections.items():
        keys = sorted(k for k in det.images if k.startswith("left_")) + sorted(k for k in det.images if k.startswith("right_"))[-1:]
        tiles = [titled(det.images[k], k.replace("_", " ").replace("round", "round "), size) for k in keys]
        rows.append(banner(hstack(tiles), name))
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 6), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    return np.concatenate(rows, 0)
