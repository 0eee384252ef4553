from __future__ import annotations

import numpy as np
import pytest

from ms_graspcorrect.cameras import capture


def test_capture_on_demand_in_state_mode(state_env):
    env = state_env("StackCups-v1")
    env.reset(seed=0)
    frames = capture(env)
    assert set(frames) == {"hand_camera", "top_camera"}
    top = frames["top_camera"]
    target = int(env.unwrapped.target_segmentation_id[0])
    assert (top.segmentation[0] == target).sum() > 20
    assert top.depth.dtype == np.float32 and 0.3 < float(np.median(top.depth)) < 1.0  # metres
    # The top camera looks straight down: its optical axis (OpenCV z) is world -z.
    r_world_to_cam = top.extrinsic[0, :, :3]
    assert np.allclose(r_world_to_cam[2], [0, 0, -1], atol=1e-4)
    with pytest.raises(ValueError, match=r"Unknown camera\(s\) \['wrist'\]"):
        capture(env, ["wrist"])


def test_back_projected_pixels_land_on_the_object(state_env):
    """A block's top face, back-projected from the top camera's depth at its pixels' centres,
    is centred on the block's pose within a pixel's fraction: with the pixel's corner instead of
    its centre (the half pixel SAPIEN's OpenCV intrinsics count from) it was 2.4-3.5 mm off."""
    from ms_graspcorrect.detection.geometry import ObjectView

    env = state_env("StackBlocks-v1")
    for seed in range(3):
        env.reset(seed=seed)
        u = env.unwrapped
        frame = capture(env, ["top_camera"])["top_camera"]
        mask = frame.segmentation[0] == int(u.target_segmentation_id[0])
        ys, xs = np.nonzero(mask)
        pts = ObjectView.from_frame(frame, mask).backproject(np.stack([xs, ys], -1), frame.depth[0][ys, xs])
        top = pts[pts[:, 2] > pts[:, 2].max() - 0.002]
        err = np.linalg.norm(top[:, :2].mean(0) - u.target_actor_pose.p[0, :2].cpu().numpy())
        assert err < 0.0013, (seed, err)
