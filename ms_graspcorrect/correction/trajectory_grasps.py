"""Grasps from demonstrations in ManiSkill's own trajectory format, for fitting a grasp prior.

:func:`trajectory_grasps` reads a trajectory in ManiSkill's ``RecordEpisode`` format (the ``.h5``
+ ``.json`` pair that ``mani_skill.trajectory.replay_trajectory`` reads, with the env states),
recorded by :func:`ms_graspcorrect.baselines.policy_recordings.record_demonstrations` or anywhere else (e.g.
ManiSkill's motion-planning solutions), and, for each episode, finds the grasp moment (the first
step whose action closes the open jaws around a movable object, as the hook's trigger sees it),
restores the state W steps earlier, renders the hand camera and returns the object as that view
sees it with the TCP at the grasp: exactly what the hook sees at its own grasp moments.

Trajectories recorded with ``robot_uids="panda"`` replay into the ``panda_wristcam`` env (the same
joints): the articulation's state is renamed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ms_graspcorrect.cameras import PRE_GRASP_WINDOW, capture
from ms_graspcorrect.detection.geometry import ObjectView
from ms_graspcorrect.grasp_moment import HAND_CAMERA, robot_segmentation_ids

from .stability import ObjectModel
from .target import grasp_target
from .trigger import GraspTrigger
from .wide_view import look_back


def _rename_robot(state: dict, u) -> dict:
    arts = state.get("articulations", {})
    robot = u.agent.robot.name
    if robot not in arts:
        other = [k for k in arts if k.startswith("panda")]
        if other:
            arts = dict(arts)
            arts[robot] = arts.pop(other[0])
            state = dict(state, articulations=arts)
    return state


def trajectory_grasps(h5_path: str | Path, env, window: int = PRE_GRASP_WINDOW,
                      max_episodes: int | None = None, progress: bool = False) -> list[tuple[ObjectModel, np.ndarray, dict]]:
    """(object model from the pre-grasp view, TCP (4, 4) at the grasp, episode info) per episode
    of a ManiSkill trajectory file whose grasp moment could be found; ``env`` must be the task's
    env with the hand camera (``make_env``). The info holds the episode's id, the grasp step,
    ``success`` as the file records it (else ``None``), ``half_span`` (the jaws' half opening at
    the grasp) and ``frame``: the object's frame as the hook fits it, from earlier frames too where
    the pre-grasp view cuts the object off (:func:`.wide_view.look_back`), and ``closed_tcp``: where
    the grasp closed, on the object as that view saw it (:func:`_closed_grasp`), or ``None``, and
    ``base_yaw``: the robot base's world yaw (rad), and ``target``: the grasped object's name."""
    import h5py
    from mani_skill.trajectory.utils import dict_to_list_of_dicts

    h5_path = Path(h5_path)
    meta = json.loads(h5_path.with_suffix(".json").read_text())
    trigger = GraspTrigger()
    u = env.unwrapped
    out = []
    from tqdm import tqdm

    with h5py.File(h5_path, "r") as f:
        for ep in tqdm(meta["episodes"][:max_episodes], desc=f"grasps {h5_path.stem}", disable=not progress):
            traj = f[f"traj_{ep['episode_id']}"]
            actions = np.asarray(traj["actions"])
            states = dict_to_list_of_dicts(_read_group(traj["env_states"]))
            reset_kwargs = dict(ep.get("reset_kwargs") or {})
            reset_kwargs.setdefault("seed", ep.get("episode_seed"))
            env.reset(**reset_kwargs)  # rebuilds what the seed randomises at reset (sizes, colours)
            for t in np.nonzero(actions[:, -1] < trigger.config.close_below)[0]:
                u.set_state_dict(_rename_robot(states[t], u))
                if not trigger.closing_open_jaws(env, _torch(actions[t][None])).any():
                    continue
                frame = capture(env, [HAND_CAMERA])[HAND_CAMERA]
                between = trigger.between_jaws(env, frame, 0)
                if not between:
                    continue
                seg, name, _ = grasp_target(u, 0, between)
                tcp = u.agent.tcp.pose.to_transformation_matrix()[0].cpu().numpy().astype(np.float64)
                half_span = float(u.agent.robot.get_qpos()[0, -2:].mean())
                w = min(window, int(t))

                def render(k: int, t=int(t), w=w):
                    if t - w - k < 0:
                        return None
                    u.set_state_dict(_rename_robot(states[t - w - k], u))
                    return capture(env, [HAND_CAMERA])[HAND_CAMERA][0]

                pre = render(0)
                mask = pre.segmentation[0] == seg
                if mask.sum() >= 12:
                    robot = robot_segmentation_ids(env)
                    model = ObjectModel.before_grasp(ObjectView.from_frame(pre, mask), pre.segmentation[0], robot, tcp)
                    frame, _ = look_back(render, seg, robot, tcp, model)
                    closed = _closed_grasp(u, states, int(t), int(t) - w, seg)
                    out.append((model, tcp, dict(episode_id=ep["episode_id"], step=int(t), success=ep.get("success"),
                                                 half_span=half_span, frame=frame, closed_tcp=closed,
                                                 base_yaw=_yaw(u.agent.robot.pose), target=name)))
                break
    return out


def _closed_grasp(u, states: list, t: int, t_view: int, seg: int, max_steps: int = 12,
                  still: float = 3e-4) -> np.ndarray | None:
    """Where the grasp at step ``t`` closed, on the object as the pre-grasp view (step ``t_view``)
    saw it: the TCP (4, 4) once the fingers stopped closing (moved under ``still`` m a step, or
    ``max_steps`` after ``t``), carried back with the object's own move since ``t_view`` (the
    simulator's pose of it). A policy's hand can still be moving at its grasp moment, and its jaws
    can push the object while they close: InsertPeg-v2's expert issues its close before its hand has
    arrived, and its jaws slide the ring. ``None`` where the object's pose cannot be read."""
    obj = u.segmentation_id_map.get(int(seg))
    if obj is None or not hasattr(obj, "pose"):
        return None
    pose = lambda: obj.pose.to_transformation_matrix()[0].cpu().numpy().astype(np.float64)  # noqa: E731
    u.set_state_dict(_rename_robot(states[max(t_view, 0)], u))
    seen = pose()
    last = None
    for k in range(t, min(t + max_steps, len(states) - 1) + 1):  # from t: a trajectory may end there
        u.set_state_dict(_rename_robot(states[k], u))
        fingers = float(u.agent.robot.get_qpos()[0, -2:].mean())
        if last is not None and k >= t + 2 and abs(fingers - last) < still:
            break
        last = fingers
    tcp = u.agent.tcp.pose.to_transformation_matrix()[0].cpu().numpy().astype(np.float64)
    return seen @ np.linalg.inv(pose()) @ tcp


def _yaw(pose) -> float:
    """The world yaw (rad) of a batched ManiSkill pose's first entry."""
    m = pose.to_transformation_matrix()[0].cpu().numpy()
    return float(np.arctan2(m[1, 0], m[0, 0]))


def _read_group(g) -> dict:
    import h5py

    return {k: (_read_group(v) if isinstance(v, h5py.Group) else np.asarray(v)) for k, v in g.items()}


def _torch(a):
    import torch

    return torch.as_tensor(a, dtype=torch.float32)
