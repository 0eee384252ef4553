"""One file per stock task of ManiSkill's motion-planning solutions (as
``mani_skill/examples/motionplanning/panda/solutions/`` has them): each module's ``grasp(p)`` and
``phases(p)`` for a :class:`~ms_graspcorrect.baselines.solution_policies.SolutionPolicy` ``p``."""

from . import peg_insertion_side, pick_cube, plug_charger, stack_cube

TASKS = {"StackCube-v1": stack_cube, "PickCube-v1": pick_cube, "PegInsertionSide-v1": peg_insertion_side,
         "PlugCharger-v1": plug_charger}
