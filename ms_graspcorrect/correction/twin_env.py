"""A second copy of the env that renders past states, so the hook never rewinds the real one.

The gate needs the hand camera W steps before the grasp, o_t(g)-W. Rendering it by restoring the
simulator to a snapshot and back is not exact: PhysX's contact caches and warm-start impulses are
not in a packed state, so a grasp the hook then keeps is not the policy's grasp bit for bit, and
with a cup wedged on a jaw that difference flipped successes into failures (StackCups-v2,
docs/history/results_rounds_1-8.md). The shadow is the same env made again from its registration (``env.spec``),
reset with the episode's seed and options (the same scene, the same colours); a snapshot is
unpacked into *its* physics and rendered there, and the real simulator is never touched.

It needs a spec to make the env from, one env, snapshots of the whole scene (``physx``: a packed
CPU PhysX state, or ``full``: ManiSkill's state dict) and an episode reset with an explicit seed
(to draw the same scene). Otherwise ``available`` is False and the hook falls back to restoring
its own simulator, as before.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from ms_graspcorrect.cameras import CameraFrame, capture


class TwinEnv:
    """Renders ``camera`` at a packed PhysX state of ``env``'s episode, in a twin env."""

    def __init__(self, env, camera: str, snapshot_kind: str):
        self.spec = getattr(env, "spec", None) or getattr(env.unwrapped, "spec", None)
        self.camera = camera
        self.kind = snapshot_kind
        self._whole_scene = env.unwrapped.num_envs == 1 and snapshot_kind in ("physx", "full")
        self._twin = None
        self._reset_kwargs: dict | None = None
        self._synced = False

    @property
    def available(self) -> bool:
        return self.spec is not None and self._whole_scene and self._reset_kwargs is not None

    def begin_episode(self, reset_kwargs: dict, eager: bool = True) -> None:
        """The real env was reset with ``reset_kwargs``; the twin follows now (``eager``: its reset,
        a scene rebuilt when the episode asks for a fresh one, then costs the episode's reset and
        not the grasp moment's latency; 0.3-0.5 s of the first correction of an episode before)
        or when it is next needed."""
        seeded = reset_kwargs.get("seed") is not None
        self._reset_kwargs = dict(reset_kwargs) if seeded else None
        self._synced = False
        if eager and self.available:
            self._sync()

    def _sync(self) -> None:
        if self._twin is None:
            self._twin = gym.make(self.spec.id, **dict(self.spec.kwargs, render_mode=None))
        if not self._synced:
            self._twin.reset(**self._reset_kwargs)
            self._synced = True

    def render(self, state) -> tuple[CameraFrame, object]:
        """The camera's frame at snapshot ``state`` (of the ring's kind) and the twin's TCP pose there."""
        if not self.available:
            raise RuntimeError("the shadow scene needs a spec, one env, whole-scene snapshots and a seeded reset")
        self._sync()
        u = self._twin.unwrapped
        if self.kind == "physx":
            u.scene.px.unpack(state)
        else:
            u.set_state_dict(state)
        frame = capture(self._twin, [self.camera])[self.camera]
        return frame, u.agent.tcp.pose

    def close(self) -> None:
        if self._twin is not None:
            self._twin.close()
            self._twin = None


ShadowScene = TwinEnv  # the name before 2026-12-18


def pre_grasp_frame(env, snapshots, shadow: TwinEnv, b: int, use_shadow: bool,
                    state=None) -> tuple[CameraFrame, np.ndarray, str]:
    """o_t(g)-W of env ``b`` (the ring's snapshot W steps back, or the snapshot ``state``), the
    TCP's 4x4 pose there, and how it was rendered: ``"shadow"`` (in the twin) or ``"restore"``
    (``env`` rewound and put back)."""
    state = snapshots.oldest if state is None else state
    if use_shadow and shadow.available:
        frame, tcp = shadow.render(state)
        return frame[0], tcp.to_transformation_matrix()[0].cpu().numpy(), "shadow"
    u, now = env.unwrapped, snapshots.newest
    snapshots.restore(state)
    frame = capture(env, [shadow.camera])[shadow.camera][b]
    tcp = u.agent.tcp.pose.to_transformation_matrix()[b].cpu().numpy()
    snapshots.restore(now)
    return frame, tcp, "restore"


def frame_steps_back(env, snapshots, shadow: TwinEnv, b: int, use_shadow: bool, steps: int) -> CameraFrame | None:
    """The hand camera's frame ``steps`` steps before the newest snapshot (as :func:`pre_grasp_frame`
    renders it), or ``None`` when the ring does not reach back so far."""
    state = snapshots.steps_back(steps)
    return None if state is None else pre_grasp_frame(env, snapshots, shadow, b, use_shadow, state)[0]
