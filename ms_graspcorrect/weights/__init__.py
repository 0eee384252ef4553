"""Weights shipped with the package (package data), each with a provenance file beside it.

``gcbc_cpu.pt``: the GCBC policy behind docs/gcbc.md's and docs/history/results_rounds_1-8.md's GCBC rows; its
``gcbc_cpu.json`` records the training command, the data, the git revision and the held-out errors.
"""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).parent
GCBC_DEFAULT = HERE / "gcbc_cpu.pt"


def default_gcbc_checkpoint() -> Path:
    """The shipped GCBC checkpoint; a clear error when this install has none."""
    if not GCBC_DEFAULT.is_file():
        raise FileNotFoundError(f"{GCBC_DEFAULT}: the shipped GCBC checkpoint is missing from this install; pass a "
                                "checkpoint trained with ms-graspcorrect-train-gcbc (docs/gcbc.md)")
    return GCBC_DEFAULT


def provenance(checkpoint: Path | str = GCBC_DEFAULT) -> dict:
    """The provenance record beside a shipped checkpoint (``<name>.json``), or ``{}``."""
    side = Path(checkpoint).with_suffix(".json")
    return json.loads(side.read_text()) if side.is_file() else {}
