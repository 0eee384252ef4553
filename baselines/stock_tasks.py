"""Moved to :mod:`ms_graspcorrect.tasks.stock` (stock-task facts beside the package's own tasks); this name stays for old imports."""

import sys

from ms_graspcorrect.tasks import stock as _moved

sys.modules[__name__] = _moved
