"""Moved to :mod:`ms_graspcorrect.correction.look_again`; this name stays for old imports."""

import sys

from ms_graspcorrect.correction import look_again as _moved

sys.modules[__name__] = _moved
