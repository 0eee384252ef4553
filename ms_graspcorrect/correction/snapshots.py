"""The ring of simulator snapshots the hook renders o_t(g)-W from: one per step, the last W + 1
(and ``extra`` more, for earlier frames: :mod:`.wide_view`)."""

from __future__ import annotations

from collections import deque


class SnapshotRing:
    """Keeps the latest ``window + 1 + extra`` snapshots of ``env``'s state, of one ``kind``:

    - ``physx``: the CPU physics system's packed state (``PhysxCpuSystem.pack``, a few us a step),
      the whole scene exactly; on the GPU backend, which cannot pack, ``full`` instead;
    - ``full``: ManiSkill's ``get_state_dict``;
    - ``robot``: the arm's joint positions only (the objects stay where they are).
    """

    def __init__(self, env, kind: str, window: int, extra: int = 0):
        self.env = env
        can_pack = callable(getattr(env.unwrapped.scene.px, "pack", None))
        self.kind = "full" if kind == "physx" and not can_pack else kind
        self.window = window
        self._states: deque = deque(maxlen=window + 1 + extra)

    def __len__(self) -> int:
        return len(self._states)

    @property
    def window_steps(self) -> int:
        """How many steps before the newest snapshot :attr:`oldest` is (W, or fewer early in an episode)."""
        return min(len(self._states) - 1, self.window)

    def steps_back(self, steps: int):
        """The snapshot ``steps`` steps before the newest, or ``None`` when the ring does not reach back so far."""
        return self._states[-1 - steps] if 0 <= steps < len(self._states) else None

    def clear(self) -> None:
        self._states.clear()

    def take(self) -> None:
        """Append the present state (the oldest drops out of a full ring)."""
        u = self.env.unwrapped
        if self.kind == "physx":
            state = u.scene.px.pack()
        else:
            state = u.agent.robot.get_qpos().clone() if self.kind == "robot" else u.get_state_dict()
        self._states.append(state)

    @property
    def oldest(self):
        """The snapshot W steps back (o_t(g)-W), or the oldest held when the episode is younger."""
        return self._states[-1 - self.window_steps]

    @property
    def newest(self):
        return self._states[-1]

    def restore(self, state) -> None:
        u = self.env.unwrapped
        if self.kind == "physx":
            u.scene.px.unpack(state)
        elif self.kind == "robot":
            u.agent.robot.set_qpos(state)
        else:
            u.set_state_dict(state)
