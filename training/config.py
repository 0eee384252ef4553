"""Moved to :mod:`ms_graspcorrect.gcbc.config` (GCBC inference lives in the package); this name stays for old imports."""

import sys

from ms_graspcorrect.gcbc import config as _moved

sys.modules[__name__] = _moved
