"""Grasp-critical Panda tasks mirroring the paper's five hard RLBench tasks."""

from .base import GraspTaskEnv
from .insert_peg import InsertPegEnv
from .insert_peg_v2 import InsertPegV2Env
from .place_cups import PlaceCupsEnv
from .place_cups_v2 import PlaceCupsV2Env
from .sort_shape import SortShapeEnv
from .sort_shape_v2 import SortShapeV2Env
from .stack_blocks import StackBlocksEnv
from .stack_blocks_v2 import StackBlocksV2Env
from .stack_cups import StackCupsEnv
from .stack_cups_v2 import StackCupsV2Env

#: This package's task ids, in the paper's order (Table 1).
TASK_IDS = ("StackBlocks-v1", "SortShape-v1", "InsertPeg-v1", "StackCups-v1", "PlaceCups-v1")
#: The tasks rebuilt at RLBench's proportions (issue 13), in the paper's order.
V2_TASK_IDS = ("StackBlocks-v2", "SortShape-v2", "InsertPeg-v2", "StackCups-v2", "PlaceCups-v2")

__all__ = ["TASK_IDS", "V2_TASK_IDS", "GraspTaskEnv", "InsertPegEnv", "InsertPegV2Env", "PlaceCupsEnv", "PlaceCupsV2Env", "SortShapeEnv", "SortShapeV2Env", "StackBlocksEnv", "StackBlocksV2Env", "StackCupsEnv", "StackCupsV2Env"]
