"""The geometric route's action on stored pairs: the comparison GCBC has to beat.

For a pair, the detector runs on the noisy frame at t(g) - W (the hook's o_t(g)-W) with the task's
instruction, and the corrected TCP is the one whose pads sit on the detected contacts, keeping
t(g)'s approach axis (:func:`ms_graspcorrect.goal.goal_tcp_pose`, the hook's
:class:`~ms_graspcorrect.correction.routes.GeometricRoute`). The pose is returned in the
robot-base frame, as a*, so that :mod:`.grasp_accuracy` scores both routes with one metric.

A pair whose detection fails keeps its noisy action (what the hook does: it keeps the policy's
grasp) and is counted.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from .pairs import find_chunks, read_chunk

FIELDS = ["seed", "task_description", "target_segmentation_id", "noisy/tcp_world", "noisy/action",
          *(f"noisy/pre/{k}" for k in ("rgb", "depth", "segmentation", "intrinsic", "extrinsic"))]


def _pose(m: np.ndarray) -> np.ndarray:
    from ms_graspcorrect.kinematics import matrix_to_quat

    q = matrix_to_quat(torch.as_tensor(m[:3, :3])[None])[0].numpy()
    return np.r_[m[:3, 3], q if q[0] >= 0 else -q]


def detect_contacts(d: dict, k: int, detector) -> tuple[np.ndarray | None, str, np.ndarray]:
    """The detector's contacts (2, 3) world on pair ``k`` of a chunk read with :data:`FIELDS`
    (``None`` and the reason when it failed), and the robot base pose (4, 4) in the world."""
    from ms_graspcorrect.correction.routes import pose_matrix
    from ms_graspcorrect.detection.geometry import ObjectView

    tcp, action = d["noisy/tcp_world"][k].astype(np.float64), d["noisy/action"][k].astype(np.float64)
    base = tcp @ np.linalg.inv(pose_matrix(action[:3], action[3:7]))
    seg = d["noisy/pre/segmentation"][k]
    view = ObjectView(d["noisy/pre/rgb"][k], d["noisy/pre/depth"][k], seg == d["target_segmentation_id"][k],
                      d["noisy/pre/intrinsic"][k].astype(np.float64), d["noisy/pre/extrinsic"][k].astype(np.float64))
    desc = d["task_description"][k]
    desc = desc.decode() if isinstance(desc, bytes) else str(desc)
    det = detector.detect(view, desc, tcp[:3, 1], base[:3, 3], keep_images=False)
    if not det.ok:
        return None, str(det.reason), base
    return np.array([det.left_world, det.right_world], dtype=np.float64), "", base


def geometric_actions(paths: Iterable[Path | str], keys: set[tuple[str, int]], detector=None,
                      progress: bool = True) -> tuple[dict[tuple[str, int], np.ndarray], list[tuple[str, int, str]]]:
    """``{(task, seed): (7,) [p, q wxyz]}`` of the geometric route for the pairs in ``keys``, and
    the ``(task, seed, reason)`` of those whose detection failed (they keep the noisy action)."""
    from ms_graspcorrect.correction.routes import CorrectionContext, GeometricRoute
    from ms_graspcorrect.detection.detector import GraspDetector

    detector = detector or GraspDetector()
    route = GeometricRoute()
    out, failed = {}, []
    bar = tqdm(total=len(keys), desc="geometric route", unit="pair", disable=not progress)
    for path in find_chunks([paths] if isinstance(paths, (str, Path)) else paths):
        d = read_chunk(path, FIELDS, check_all=False)
        task = str(d["attrs"]["task"])
        for k, seed in enumerate(d["seed"].tolist()):
            if (task, seed) not in keys:
                continue
            contacts, reason, base = detect_contacts(d, k, detector)
            if contacts is not None:
                ctx = CorrectionContext(env=None, b=0, frame=None, pre_frame=None, contacts=contacts,
                                        tcp_world=d["noisy/tcp_world"][k].astype(np.float64), action=d["noisy/action"][k])
                pose = route.corrected_pose(ctx)
                out[(task, seed)] = _pose(np.linalg.inv(base) @ pose)
            else:
                failed.append((task, seed, reason))
                out[(task, seed)] = d["noisy/action"][k, :7].astype(np.float64)
            bar.update(1)
    bar.close()
    return out, failed
