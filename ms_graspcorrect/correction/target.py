"""Which object the grasp is for, and the instruction that goes with it.

The target is the movable object the trigger saw between the jaws (the one with the most pixels
there). On this package's tasks the instruction names the target, so the task's target is taken
when it is among the objects between the jaws. Stock ManiSkill tasks have no instruction; they get
one from :data:`STOCK_DESCRIPTIONS` (or "pick up the <actor name>"). No object pose is read.
"""

from __future__ import annotations

from ms_graspcorrect.tasks.stock import STOCK_DESCRIPTIONS  # noqa: F401 (re-exported)


def task_id(u) -> str:
    return u.spec.id if getattr(u, "spec", None) is not None else type(u).__name__


def grasp_target(u, b: int, between: dict[int, int]) -> tuple[int, str, str]:
    """(segmentation id, name, instruction) of env ``b``'s grasp target, from the ids between the
    jaws (id -> pixels; see :class:`~.trigger.GraspTrigger`)."""
    from ms_graspcorrect.tasks.base import GraspTaskEnv

    if not between:
        raise ValueError("no movable object between the jaws")
    seg = max(between, key=between.get)
    if isinstance(u, GraspTaskEnv):
        task_seg = int(u.target_segmentation_id[b])
        if task_seg in between:
            seg = task_seg
        desc = u.task_description[b]
    else:
        desc = None
    obj = u.segmentation_id_map.get(seg)
    name = getattr(obj, "name", str(seg))
    if desc is None:
        desc = STOCK_DESCRIPTIONS.get(task_id(u), f"pick up the {name}")
    return seg, name, desc
