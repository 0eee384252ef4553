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
