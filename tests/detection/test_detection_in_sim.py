"""Detection on a real rendered pre-grasp frame, against the expert's finger contacts."""

from __future__ import annotations

import numpy as np
import pytest

from ms_graspcorrect.baselines import GraspNoise
from ms_graspcorrect.detection.detector import DetectionConfig, GraspDetector
from ms_graspcorrect.evaluation.detection import contact_errors, evaluate, pre_grasp_view, expert_pad_contacts


@pytest.mark.parametrize("task", ["StackBlocks-v1", "StackCups-v1"])
def test_offline_contacts_land_on_the_target_near_the_reference(task, state_env):
    env = state_env(task)
    ref = expert_pad_contacts(env, seed=1)
    assert 0.01 < np.linalg.norm(ref[0] - ref[1]) < 0.08  # the pads closed on the object
    view, closing, base = pre_grasp_view(env, 1, GraspNoise())
    assert view.mask.sum() > 50
    det = GraspDetector().detect(view, env.unwrapped.task_description[0], closing, base)
    assert det.ok, det.reason
    for px in (det.left_px, det.right_px):
        x, y = np.round(px).astype(int)
        assert view.mask[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2].any()
    errors = contact_errors(np.array([det.left_world, det.right_world]), ref)
    assert errors.max() < 0.02, errors


def test_evaluation_resumes_and_records_every_config(tmp_path, state_env):
    configs = {"a": DetectionConfig(rounds=2)}
    rows = evaluate(["SortShape-v1"], range(1), tmp_path, configs=configs, progress=False)
    assert len(rows) == 1 and rows[0]["config"] == "a" and len(rows[0]["error_3d"]) == 2
    assert (tmp_path / "traces" / "SortShape-v1_seed0_a" / "detection.json").exists()
    rows = evaluate(["SortShape-v1"], range(1), tmp_path, configs=configs, progress=False)
    assert len(rows) == 1  # nothing ran twice
