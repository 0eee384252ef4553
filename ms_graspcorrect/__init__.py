"""GraspCorrect for ManiSkill 3.

Importing this package registers its tasks with ManiSkill (``gym.make("StackBlocks-v1")`` etc.).
"""

from ms_graspcorrect.envs import prepare_runtime

prepare_runtime()  # a writable XDG_RUNTIME_DIR for the Vulkan loader, only if none is set

from ms_graspcorrect import tasks as _tasks  # noqa: E402,F401  (registers the environments)
from ms_graspcorrect.tasks import TASK_IDS  # noqa: E402

__all__ = ["TASK_IDS"]
__version__ = "0.1.0"
