"""Grasp-critical Panda tasks mirroring the paper's five hard RLBench tasks."""

from .base import GraspTaskEnv
from .insert_peg import InsertPegEnv
from .place_cups import PlaceCupsEnv
from .sort_shape import SortShapeEnv
from .stack_blocks import StackBlocksEnv
from .stack_cups import StackCupsEnv

#: This package's task ids, in the paper's order (Table 1).
TASK_IDS = ("StackBlocks-v1", "SortShape-v1", "InsertPeg-v1", "StackCups-v1", "PlaceCups-v1")

__all__ = ["TASK_IDS", "GraspTaskEnv", "InsertPegEnv", "PlaceCupsEnv", "SortShapeEnv", "StackBlocksEnv", "StackCupsEnv"]
