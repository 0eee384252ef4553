"""How the hook sits with ManiSkill's ``RecordEpisode``: a recorder *around* the hook would store
the policy's actions, which the hook ignores while it re-grasps (:func:`outer_recorder` finds one
on the call stack; the hook refuses it at ``reset`` with :data:`OUTER_RECORDER_MESSAGE`). The
working order, ``GraspCorrect(RecordEpisode(env, ...), config)``, is
:func:`ms_graspcorrect.maniskill.record_episode`."""

from __future__ import annotations

import sys


def outer_recorder(wrapper):
    """The ManiSkill ``RecordEpisode`` wrapped around ``wrapper`` whose method is calling into it
    now (found on the call stack), or ``None``. A wrapper does not know its outer wrappers; the
    call stack of its ``reset`` does."""
    from mani_skill.utils.wrappers.record import RecordEpisode

    frame = sys._getframe(1)
    while frame is not None:
        code = frame.f_code
        if code.co_argcount and code.co_varnames[0] == "self":
            obj = frame.f_locals.get("self")
            if isinstance(obj, RecordEpisode):
                inner = obj.env
                while inner is not None:
                    if inner is wrapper:
                        return obj
                    inner = getattr(inner, "env", None)
        frame = frame.f_back
    return None


OUTER_RECORDER_MESSAGE = (
    "RecordEpisode(GraspCorrect(env)) records the policy's actions, which the hook ignores while it re-grasps "
    "(with blocking=True, one action for a whole correction's sub-steps), so its trajectories do not replay. "
    "Put the recorder inside the hook: GraspCorrect(RecordEpisode(env, output_dir, ...), config), "
    "or use ms_graspcorrect.maniskill.record_episode(env, output_dir, config, ...)."
)
