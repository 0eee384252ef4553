"""The ring of simulator snapshots the hook renders o_t(g)-W from: one per step, the last W + 1."""

from __future__ import annotations

from collections import deque


class SnapshotRing:
    """Keeps the latest ``window + 1`` snapshots of ``env``'s state, of one ``kind``:

    - ``physx``: the CPU physics system's packed state (``PhysxCpuSystem.pack``, a few us a step),
      the whole scene exactly; on the GPU backend, which cannot pack, ``full`` instead;
    - ``full``: ManiSkill's ``get_state_dict``;
    - ``robot``: the arm's joint positions only (the objects stay where they are).
    """

    def __init__(self, env, kind: str, window: int):
        self.env = env
        can_pack = callable(getattr(env.unwrapped.scene.px, "pack", None))
        self.kind = "full" if kind == "physx" and not can_pack else kind
        self._states: deque = deque(maxlen=window + 1)

    def __len__(self) -> int:
        return len(self._states)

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
        return self._states[0]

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
