"""Moved to :mod:`ms_graspcorrect.training.grasp_accuracy`; this name stays for old imports."""

import sys

from ms_graspcorrect.training import grasp_accuracy as _moved

sys.modules[__name__] = _moved
