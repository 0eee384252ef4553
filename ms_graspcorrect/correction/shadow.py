"""Moved to :mod:`ms_graspcorrect.correction.twin_env`; this name stays for old imports."""

import sys

from ms_graspcorrect.correction import twin_env as _moved

sys.modules[__name__] = _moved
