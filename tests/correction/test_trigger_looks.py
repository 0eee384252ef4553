"""The grasp moment under imperfect sensing: a segmenter that misses the object between the jaws on
the trigger's frame is given the camera's next frames at the same pose, and only then is the grasp
let go uncorrected; exact frames are looked at once."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ms_graspcorrect.baselines import ScriptedExpert
from ms_graspcorrect.correction.seeing import HookEyes
from ms_graspcorrect.correction.trigger import GraspTrigger
from ms_graspcorrect.grasp_moment import run_to_grasp
from ms_graspcorrect.perception_repair import PerceptionConfig
from ms_graspcorrect.sensing import SensingConfig

REALISTIC = SensingConfig(mode="realistic")


@pytest.fixture(scope="module")
def moment(state_env):
    """StackCube-v1 seed 1 at the clean expert's grasp moment: the jaws open around cube A."""
    env = state_env("StackCube-v1")
    shot = run_to_grasp(env, ScriptedExpert(env), seed=1, pre_frame=False).frame
    return env, shot, int(env.unwrapped.cubeA.per_scene_id[0])


def _look(env, shot, sensing, seed=3, perception=PerceptionConfig()):
    eyes = HookEyes(sensing, perception)
    eyes.reset(env, seed, 0)
    seen, between = eyes.between_jaws(GraspTrigger(), env, shot, eyes.see(shot), 0)
    return eyes, seen, between


def test_exact_frames_are_looked_at_once(moment):
    env, shot, target = moment
    eyes, seen, between = _look(env, shot, SensingConfig())
    assert seen is shot and eyes.looks[0] == 1 and between[target] >= GraspTrigger().config.min_pixels
    eyes, seen, between = _look(env, shot, replace(REALISTIC, miss_prob=0.0))  # found on the first frame
    assert eyes.looks[0] == 1 and target in between and seen.measured is not None
    # exact frames, repaired: another look at the same frame would see the same, so none is taken
    blank = replace(shot, segmentation=np.zeros_like(shot.segmentation))
    eyes, seen, between = _look(env, blank, SensingConfig(), perception=PerceptionConfig(repair="always"))
    assert between == {} and eyes.looks[0] == 1


def test_a_segmenter_that_always_misses_is_given_up_on_after_the_retries(moment):
    env, shot, target = moment
    for retries in (0, 2):
        eyes, seen, between = _look(env, shot, replace(REALISTIC, miss_prob=1.0), perception=PerceptionConfig(retries=retries))
        assert between == {} and eyes.looks[0] == retries + 1 and not (seen.segmentation[0] == target).any()


def test_a_missed_object_is_found_on_the_next_frame_without_moving_the_main_streams_noise(moment):
    """miss_prob 0.5 over 16 episode seeds: where the first frame missed the cube and a later one
    found it, that later frame is the one handed on; and the frames the hook sees after the grasp
    moment carry the noise they would have carried without the extra looks."""
    env, shot, target = moment
    coin = replace(REALISTIC, miss_prob=0.5)
    found_later = 0
    for seed in range(16):
        eyes, seen, between = _look(env, shot, coin, seed=seed)
        first = HookEyes(coin, PerceptionConfig())
        first.reset(env, seed, 0)
        missed = not (first.see(shot).segmentation[0] == target).any()
        assert (eyes.looks[0] > 1) == missed
        if missed and between:
            found_later += 1
            assert target in between and (seen.segmentation[0] == target).any()
        # the next main-stream frame: as for eyes that never looked again
        assert (eyes.see(shot).depth == first.see(shot).depth).all()
    assert found_later >= 2


def test_an_episodes_row_carries_what_the_camera_saw(state_env):
    """The evaluation's row keeps the record's perception: the confidence the gate read and the
    frames the grasp moment took (``None`` under exact sensing, where nothing is measured)."""
    from ms_graspcorrect.correction import CorrectionConfig, GraspCorrect
    from ms_graspcorrect.evaluation.with_without import run_episode

    env = state_env("StackCube-v1")
    rows = {}
    for name, sensing in (("exact", SensingConfig()), ("realistic", REALISTIC)):
        hook = GraspCorrect(env, CorrectionConfig(compose_goal=False, sensing=sensing))
        rows[name] = run_episode(env, hook, ScriptedExpert(env), seed=1, max_steps=60)
        hook.release()
    assert "step" in rows["exact"] and rows["exact"]["perception"] is None
    p = rows["realistic"]["perception"]
    assert 0.0 < p["confidence"] <= 1.0 and p["trigger_looks"] >= 1 and p["trusted"] == (p["confidence"] >= 0.6)


def _first_record(env, config, seed: int) -> dict:
    """The hook's first record of StackCube-v1 episode ``seed`` under the clean expert."""
    from ms_graspcorrect.correction import GraspCorrect

    hooked, expert = GraspCorrect(env, config), ScriptedExpert(env)
    hooked.reset(seed=seed)
    expert.reset(seed)
    try:
        for _ in range(expert.horizon):
            _, _, _, _, info = hooked.step(expert.act())
            if info.get("graspcorrect"):
                return info["graspcorrect"][0]
    finally:
        hooked.release()
    raise AssertionError("the hook never triggered")


def test_the_hook_judges_the_look_that_found_the_object(state_env):
    """Seed 11 with a segmenter that misses an object on every other frame: the closing frame
    misses the cube and a further look finds it, so the hook triggers at the exact hook's step and
    hands that look on as o_t(g): the grasp-frame gate keeps the stable grasp on it (on the frame
    that missed the cube it finds nothing to judge, and the hook goes on to o_t(g)-W)."""
    from ms_graspcorrect.correction import CorrectionConfig

    env = state_env("StackCube-v1")
    coin = replace(REALISTIC, miss_prob=0.5)
    exact = _first_record(env, CorrectionConfig(compose_goal=False), 11)
    looked = _first_record(env, CorrectionConfig(compose_goal=False, sensing=coin), 11)
    assert looked["perception"]["trigger_looks"] > 1 and looked["step"] == exact["step"]
    gated = _first_record(env, CorrectionConfig(compose_goal=False, sensing=coin, keep_from_grasp_frame=True), 11)
    assert gated["step"] == exact["step"] and gated["reason"] == "policy-grasp-stable (at the grasp frame)", gated["reason"]
