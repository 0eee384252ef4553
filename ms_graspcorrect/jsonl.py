"""Append-only JSONL results files: one JSON object a line, each line on disk before the next.

Runs write a row as each episode or detection finishes, so an interrupted run loses at most the
line it was writing and resumes from what is on disk.
"""

from __future__ import annotations

import json
import os
from pathlib import Path


def append_row(f, row: dict) -> None:
    """Write ``row`` as one line to the open file ``f`` and make sure it reached the disk."""
    f.write(json.dumps(row) + "\n")
    f.flush()
    os.fsync(f.fileno())


def read_results(path: Path) -> list[dict]:
    """Rows of a JSONL results file; a torn last line (a killed run) is ignored, a corrupt line
    elsewhere is an error naming the file and line."""
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    out = []
    for line_no, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            if line_no != len(lines):
                raise ValueError(f"{path}: line {line_no} is not valid JSON; the file is corrupt") from None
    return out


def group_by(rows, *keys: str) -> dict[tuple, list[dict]]:
    """Rows grouped by the values of ``keys``, in sorted key order."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    return dict(sorted(groups.items()))
