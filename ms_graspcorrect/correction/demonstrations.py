"""Moved to :mod:`ms_graspcorrect.correction.trajectory_grasps`; this name stays for old imports."""

import sys

from ms_graspcorrect.correction import trajectory_grasps as _moved

sys.modules[__name__] = _moved
