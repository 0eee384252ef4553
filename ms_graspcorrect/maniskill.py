"""ManiSkill's command-line tools with this package's tasks registered, and recording with the hook.

ManiSkill 3.0.1's tools (``mani_skill.trajectory.replay_trajectory``,
``mani_skill.examples.demo_random_action``, ...) make their env with ``gym.make(env_id)``, and
neither ManiSkill nor gymnasium 1.x imports third-party packages that register envs (gymnasium's
``gymnasium.envs`` entry-point plugins went in 1.0), so ``StackBlocks-v1`` and the other tasks
here are unknown to them (``NameNotFound``). Run the tool through this module instead::

    python -m ms_graspcorrect.maniskill replay_trajectory --traj-path demos/StackBlocks-v1/traj.h5 [-n 4]
    python -m ms_graspcorrect.maniskill demo_random_action -e StackBlocks-v1 --render-mode none
    python -m ms_graspcorrect.maniskill mani_skill.trajectory.replay_trajectory ...   # any module

It imports :mod:`ms_graspcorrect` (which registers the tasks), then runs the tool as ``__main__``
with the remaining arguments. The tool's code runs in this module's namespace, so that the
processes ``replay_trajectory -n N`` spawns on the CPU backend import this module first and
know the tasks too.

Recording an env with the hook: put ManiSkill's ``RecordEpisode`` *inside* the hook,
``GraspCorrect(RecordEpisode(env, ...), config)`` (or :func:`record_episode`): the recorder then
sees every env step with the action actually sent, the re-grasp's included, and its
trajectories replay. ``RecordEpisode(GraspCorrect(env))`` would record the policy's actions,
which the hook ignores while it re-grasps; the hook refuses it at ``reset``
(:func:`outer_recorder`).
"""

from __future__ import annotations

import importlib.util
import os
import runpy
import sys

import ms_graspcorrect  # noqa: F401  (registers the tasks)
from ms_graspcorrect.correction.recording import OUTER_RECORDER_MESSAGE, outer_recorder  # noqa: F401  (its old home)

#: Where a bare tool name is looked for, in this order (``mani_skill.<package>.<name>``).
TOOL_PACKAGES = ("trajectory", "examples", "examples.benchmarking", "utils")
#: Set for the tool's spawned processes: the tool whose code this module runs when one of them
#: imports it as its main module.
TOOL_ENV = "MS_GRASPCORRECT_MANISKILL_TOOL"
USAGE = """usage: python -m ms_graspcorrect.maniskill TOOL [ARGS...]

Runs a ManiSkill tool module with ms_graspcorrect's tasks registered. TOOL is a module name,
e.g. replay_trajectory, demo_random_action (looked up in mani_skill.trajectory, .examples,
.examples.benchmarking, .utils) or a full module path (mani_skill.trajectory.replay_trajectory).

  python -m ms_graspcorrect.maniskill replay_trajectory --traj-path traj.h5 --save-traj
  python -m ms_graspcorrect.maniskill demo_random_action -e StackBlocks-v1 --render-mode none
  python -m ms_graspcorrect.maniskill replay_trajectory --help
"""


def resolve_tool(name: str) -> str:
    """The module path of ManiSkill tool ``name`` (a bare module name or a dotted path)."""
    candidates = [name] if "." in name else []
    candidates += [f"mani_skill.{p}.{name}" for p in TOOL_PACKAGES] + [f"mani_skill.{name}"]
    for module in candidates:
        try:
            if importlib.util.find_spec(module) is not None:
                return module
        except ModuleNotFoundError:  # a parent package does not exist
            continue
    raise SystemExit(f"ms_graspcorrect.maniskill: no ManiSkill tool module {name!r} (tried {', '.join(candidates)})")


def _exec_tool(module: str, namespace: dict, run_name: str) -> None:
    """Run ``module``'s code in ``namespace`` under ``__name__ == run_name``, keeping the
    namespace's ``__spec__`` (which multiprocessing's spawn reads to import the main module)."""
    spec = importlib.util.find_spec(module)
    code = spec.loader.get_code(module)
    namespace.update(__name__=run_name, __file__=spec.origin, __package__=spec.parent, __loader__=spec.loader)
    exec(code, namespace)


def main(argv: list[str] | None = None) -> None:
    """``python -m ms_graspcorrect.maniskill TOOL [ARGS...]``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE, end="")
        raise SystemExit(0 if argv else 2)
    module = resolve_tool(argv[0])
    origin = importlib.util.find_spec(module).origin
    sys.argv = [origin, *argv[1:]]
    if __name__ == "__main__":  # run as a script: the tool's code becomes this process's __main__
        os.environ[TOOL_ENV] = module
        _exec_tool(module, sys.modules["__main__"].__dict__, "__main__")
    else:  # called from Python: a process spawned by the tool will not have the tasks registered
        runpy.run_module(module, run_name="__main__", alter_sys=True)


def record_episode(env, output_dir: str, config=None, **record_kwargs):
    """``GraspCorrect(RecordEpisode(env, output_dir, **record_kwargs), config)``: the order in which
    ManiSkill's recorder sees every action the env executed, the hook's re-grasps included, so that
    ``python -m ms_graspcorrect.maniskill replay_trajectory`` replays what happened. The recorder is
    ``hook.env``; call its ``flush_trajectory()`` / the hook's ``close()`` as usual."""
    from mani_skill.utils.wrappers.record import RecordEpisode

    from ms_graspcorrect.correction import GraspCorrect

    return GraspCorrect(RecordEpisode(env, output_dir, **record_kwargs), config)


if __name__ == "__main__":
    main()
elif __name__ == "__mp_main__" and os.environ.get(TOOL_ENV):
    # A process the tool spawned (multiprocessing imports the parent's main module under this
    # name): define the tool's functions here, where the pickled references to them point.
    _exec_tool(os.environ[TOOL_ENV], globals(), "__mp_main__")
