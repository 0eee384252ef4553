"""The tipped-object guard on real renders of StackCups-v2's cups: a cup tipped onto its base's
edge reads its rim's tilt and rises; the guard keeps the policy's grasp for a cup tipped 40 deg
(past where the rise alone saturates) and not for one tipped 15 deg or standing."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
from mani_skill.utils.structs.pose import Pose

from ms_graspcorrect.cameras import capture
from ms_graspcorrect.correction import CorrectionConfig
from ms_graspcorrect.correction.tipping import object_rise, plane_normals, tipped, top_tilt
from ms_graspcorrect.detection.geometry import ObjectView
from ms_graspcorrect.envs import make_env


@pytest.fixture(scope="module")
def cup_views():
    """view(tilt_deg): the top camera's view of the target cup tipped by ``tilt_deg`` about the
    edge of its base (0: as it stands)."""
    env = make_env("StackCups-v2", obs_mode="state")
    env.reset(seed=0)
    u = env.unwrapped
    cup = u.cups[int(u._target_actors()[1][0])]
    seg_id = int(cup.per_scene_id[0])
    p0 = cup.pose.p.clone()

    def view(tilt_deg: float) -> ObjectView:
        a = math.radians(tilt_deg)
        p = p0.clone()
        p[:, 0] += u.BOTTOM_R * (1 - math.cos(a))
        p[:, 2] += u.BOTTOM_R * math.sin(a)
        cup.set_pose(Pose.create_from_pq(p=p, q=torch.tensor([[math.cos(a / 2), 0.0, math.sin(a / 2), 0.0]])))
        frame = capture(env, ["top_camera"])["top_camera"][0]
        return ObjectView.from_frame(frame, frame.segmentation[0] == seg_id)

    yield view
    env.close()


def test_a_cup_tipped_up_by_a_jaw_is_seen_to_rise(cup_views):
    """object_rise: a cup tilted 20 deg about its base's edge rises past the hook's max_rise; the
    same cup untouched does not rise."""
    upright = cup_views(0)
    assert abs(object_rise(upright, cup_views(0))) < 0.002
    assert object_rise(upright, cup_views(20)) > CorrectionConfig().max_rise


@pytest.mark.parametrize("tilt", [0, 15, 30])
def test_the_rims_plane_reads_the_cups_tilt(cup_views, tilt):
    assert top_tilt(cup_views(tilt)) == pytest.approx(tilt, abs=3.0)


def test_a_cup_tipped_further_reads_further_than_the_guards_threshold(cup_views):
    """Past about 40 deg flats of the cup's wall face up as much as its rim and may be taken for
    its top (45 deg reads 50-55): still past the 30 deg the guard keeps the grasp at."""
    assert top_tilt(cup_views(45)) > CorrectionConfig().execution.max_tip_deg + 10


def test_the_guard_keeps_a_cup_tipped_past_where_its_top_stops_rising(cup_views):
    """From 25 to 40 deg the rim's highest point rises a few mm more (the rise guard cannot tell
    them apart); the rim's plane can. A cup tipped 15 deg is re-grasped (it rocks back)."""
    x = CorrectionConfig().execution
    upright, tipped_25, tipped_40 = cup_views(0), cup_views(25), cup_views(40)
    assert object_rise(tipped_25, tipped_40) < x.max_rise
    no_rise = replace(x, max_rise=0.1)  # the rise guard out of the way
    rise_only = replace(no_rise, max_tip_deg=None)
    assert tipped(upright, tipped_40, rise_only) is None
    reason = tipped(upright, tipped_40, no_rise)
    assert reason is not None and "tilted from 0 to" in reason
    assert tipped(upright, cup_views(15), no_rise) is None
    assert tipped(upright, upright, x) is None


def test_a_tilt_without_a_rise_is_not_a_tip(cup_views):
    """The rim's tilt counts only with a rise past ``min_tip_rise`` (an upright cup's short arc of
    rim at o_t(g) can read tilted): the same tipped cup with the bar set over its rise is not."""
    x = replace(CorrectionConfig().execution, max_rise=1.0)
    upright, tipped_40 = cup_views(0), cup_views(40)
    rise = object_rise(upright, tipped_40)
    assert tipped(upright, tipped_40, x) is not None
    assert tipped(upright, tipped_40, replace(x, min_tip_rise=rise + 0.001)) is None


def test_plane_normals_cover_the_cap_evenly():
    n = plane_normals(step_deg=2.0, steepest_deg=60.0)
    assert abs(float((n ** 2).sum(1).max()) - 1.0) < 1e-9
    tilt = torch.rad2deg(torch.arccos(torch.as_tensor(n[:, 2]))).numpy()
    assert tilt.min() == 0.0 and 59.0 < tilt.max() <= 60.0 + 1e-9
