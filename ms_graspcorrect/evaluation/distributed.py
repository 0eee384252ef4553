"""Moved to :mod:`ms_graspcorrect.distributed` (run machinery, on the ground floor); this name stays for old imports."""

import sys

from ms_graspcorrect import distributed as _moved

sys.modules[__name__] = _moved
