"""Moved to :mod:`ms_graspcorrect.gcbc.model` (GCBC inference lives in the package); this name stays for old imports."""

import sys

from ms_graspcorrect.gcbc import model as _moved

sys.modules[__name__] = _moved
