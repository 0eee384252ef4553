"""Iterative VQA on synthetic views (exact geometry) and against a real chat-completions server."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ms_graspcorrect.cameras import CameraFrame
from ms_graspcorrect.detection.detector import DetectionConfig, GraspDetector
from ms_graspcorrect.detection.geometry import ObjectView, ordered_contour
from ms_graspcorrect.detection.selectors import VLMSelector
from ms_graspcorrect.detection.vlm import OpenAIChatVLM, VLMConfig

from .chat_server import ChatServer

F, C, H = 100.0, 48.0, 96  # focal length, principal point, image size


def synthetic_view(mask: np.ndarray, top_depth=0.25, table_depth=0.30) -> ObjectView:
    """A camera looking straight down (camera frame = world frame, z = depth)."""
    rgb = np.full((H, H, 3), 120, np.uint8)
    rgb[mask] = (200, 40, 40)
    depth = np.where(mask, top_depth, table_depth).astype(np.float32)
    k = np.array([[F, 0, C], [0, F, C], [0, 0, 1]], np.float32)
    ext = np.c_[np.eye(3), np.zeros(3)].astype(np.float32)
    return ObjectView(rgb, depth, mask, k, ext)


def rect_mask(x0, x1, y0, y1):
    m = np.zeros((H, H), bool)
    m[y0:y1, x0:x1] = True
    return m


def px_to_m(px, depth=0.25):
    return px * depth / F


def test_offline_detection_pinches_a_block_across_the_hands_closing_axis():
    mask = rect_mask(30, 60, 35, 55)  # 30 px wide (x), 20 px tall (y)
    det = GraspDetector().detect(synthetic_view(mask), "stack the red block on the blue block",
                                 hand_closing_world=np.array([1.0, 0.0, 0.0]))
    assert det.ok and det.vlm_calls == 0
    left, right = np.array(det.left_px), np.array(det.right_px)
    for p in (left, right):
        assert mask[int(round(p[1])), int(round(p[0]))]
    # Closing along x (the hand's axis): the contacts sit on the left and right faces.
    assert abs(abs(left[0] - right[0]) - 29) <= 3 and abs(left[1] - right[1]) <= 3
    width = np.linalg.norm(np.subtract(det.left_world, det.right_world))
    assert width == pytest.approx(px_to_m(29), abs=px_to_m(3))
    # 3D contacts are below the top surface by the grasp depth.
    assert det.left_world[2] == pytest.approx(0.25 - DetectionConfig().grasp_depth, abs=1e-6)
    assert len(det.rounds) == 2 * 4 and det.rounds[-1]["chosen"] and len(det.rounds[3]["chosen"]) == 1


def test_hollow_square_is_pinched_at_a_wall_not_across_the_ring():
    mask = rect_mask(28, 68, 28, 68) & ~rect_mask(38, 58, 38, 58)  # 40 px ring, 10 px walls
    assert ordered_contour(mask).length > 200  # outer (~156 px) and inner (~76 px) boundaries
    det = GraspDetector().detect(synthetic_view(mask), "put the ring on the red spoke",
                                 hand_closing_world=np.array([1.0, 0.0, 0.0]), robot_base_world=np.array([-1.0, 0, 0]))
    assert det.ok
    gap_px = np.linalg.norm(np.subtract(det.left_px, det.right_px))
    assert 6 <= gap_px <= 14, f"contacts {det.left_px} {det.right_px} are not across one wall"


def test_empty_mask_is_a_clear_no_detection():
    det = GraspDetector().detect(synthetic_view(np.zeros((H, H), bool)), "x", np.array([1.0, 0, 0]))
    assert not det.ok and "covers 0 pixels" in det.reason and det.left_px is None


def test_mask_must_match_frame():
    frame = CameraFrame(*(np.zeros((1, 8, 8, 3), np.uint8), np.zeros((1, 8, 8), np.float32), np.zeros((1, 8, 8), np.int32),
                          np.eye(3)[None], np.zeros((1, 3, 4)), np.eye(4)[None]))
    with pytest.raises(ValueError, match=r"mask shape \(4, 4\) does not match the frame's \(8, 8\)"):
        ObjectView.from_frame(frame, np.zeros((4, 4), bool))


def test_config_validation():
    with pytest.raises(ValueError, match="num_candidates > top_n"):
        DetectionConfig(num_candidates=3, top_n=3)


def vlm_detector(url, **cfg):
    vlm = OpenAIChatVLM(VLMConfig(base_url=url, model="m", api_key="", backoff_s=0.01, **cfg))
    return GraspDetector(selector=VLMSelector(vlm))


def test_vlm_detection_makes_the_papers_calls(tmp_path):
    mask = rect_mask(30, 60, 35, 55)
    with ChatServer() as server:
        server.script = [("ok", "Left: Position the left gripper on the block's left face. "
                                "Right: Position the right gripper on the block's right face.")]
        server.script += [("ok", '{"points": [0, 1, 2]}')] * 3 + [("ok", '{"points": [1]}')]
        server.script += [("ok", '{"points": [4, 5, 6]}')] * 3 + [("ok", '{"points": [5]}')]
        det = vlm_detector(server.url).detect(synthetic_view(mask), "stack the red block", np.array([1.0, 0, 0]))
        requests = [r["body"]["messages"][0]["content"][0]["text"] for r in server.requests]
    assert det.vlm_calls == 1 + 2 * 4 == len(requests)
    assert "performing the task 'stack the red block'" in requests[0]
    assert "left face" in requests[1] and "indicates the left gripper" not in requests[1]
    assert all("red circle indicates the left gripper" in t for t in requests[5:])
    assert all(r["fallback"] is None for r in det.rounds)
    assert det.rounds[3]["chosen"] == [1] and det.rounds[7]["chosen"] == [5]  # the VLM's picks are used
    assert det.right_px == det.rounds[7]["candidates"][5]
    assert det.descriptions["rule"] == "format" and det.confidence == 1.0
    path = det.save(tmp_path / "trace")
    saved = json.loads(path.read_text())
    assert saved["vlm_calls"] == 9 and len(list((tmp_path / "trace").glob("*.png"))) == 8


@pytest.mark.parametrize("behaviour", [("garbage", "<html>"), ("status", 500), ("ok", "no idea, sorry"),
                                       ("ok", '{"points": [77, 99]}')])
def test_unusable_vlm_answers_fall_back_safely(behaviour):
    mask = rect_mask(30, 60, 35, 55)
    with ChatServer() as server:
        server.script = [behaviour] * 40
        det = vlm_detector(server.url, max_retries=0).detect(synthetic_view(mask), "x", np.array([1.0, 0, 0]))
    assert det.ok, det.reason  # the offline selector stood in
    assert det.descriptions["rule"] == "generic"
    assert all(r["fallback"] for r in det.rounds) and det.confidence == 0.0


def test_vlm_timeout_falls_back_within_bounds():
    mask = rect_mask(30, 60, 35, 55)
    with ChatServer() as server:
        server.script = [("sleep", 0.5)] * 20
        det = vlm_detector(server.url, timeout_s=0.1, max_retries=0).detect(
            synthetic_view(mask), "x", np.array([1.0, 0, 0]), keep_images=False)
    assert det.ok and all(r["fallback"] for r in det.rounds)
    assert det.seconds < 9 * 0.5 + 2


def test_langsam_needs_local_weights(tmp_path):
    from ms_graspcorrect.detection.segmenters import LangSAMSegmenter

    with pytest.raises(FileNotFoundError, match=r"LangSAM weights not found: .*sam.pth"):
        LangSAMSegmenter(tmp_path / "sam.pth", tmp_path / "gdino.pth")
    (tmp_path / "sam.pth").write_bytes(b"x")
    (tmp_path / "gdino.pth").write_bytes(b"x")
    with pytest.raises(ImportError, match="needs the `lang-sam` package"):
        LangSAMSegmenter(tmp_path / "sam.pth", tmp_path / "gdino.pth")
