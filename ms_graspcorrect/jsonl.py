"""Append-only JSONL results files: one JSON object a line, each line on disk before the next.

Runs write a row as each episode or detection finishes, so an interrupted run loses at most the
line it was writing and resumes from what is on disk. Open such a file for appending with
:func:`open_append`: it first cuts a torn last line (:func:`heal`), so the next row starts on a
line of its own instead of being glued to the fragment.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import TextIO

try:
    import fcntl
except ImportError:  # not POSIX: no locking between processes
    fcntl = None

_TAIL_BLOCK = 1 << 16


def _lock(f, on: bool) -> None:
    if fcntl is not None:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX if on else fcntl.LOCK_UN)


def append_row(f, row: dict) -> None:
    """Write ``row`` as one line to the open file ``f`` and make sure it reached the disk.

    The write holds an exclusive ``flock`` on the file, so processes sharing the file never
    interleave lines and :func:`heal` never cuts a line another process is writing."""
    line = json.dumps(row) + "\n"
    _lock(f, True)
    try:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())
    finally:
        _lock(f, False)


def _last_line_start(f, size: int) -> int:
    """Offset of the first byte of the file's last line (the line holding byte ``size - 1``)."""
    pos = size - 1  # the last line's own final byte (a newline or not) does not mark its start
    while pos > 0:
        lo = max(0, pos - _TAIL_BLOCK)
        f.seek(lo)
        k = f.read(pos - lo).rfind(b"\n")
        if k >= 0:
            return lo + k + 1
        pos = lo
    return 0


def heal(path: Path | str) -> int:
    """Cut a torn last line (one that is not valid JSON, with or without its newline) back to the
    end of the last complete line; returns the bytes dropped.

    The dropped bytes are appended to ``<name>.torn`` beside the file and a warning names both.
    A last line that is valid JSON but lacks its newline gets the newline (0 bytes dropped)."""
    path = Path(path)
    if not path.exists():
        return 0
    with path.open("r+b") as f:
        _lock(f, True)
        try:
            size = f.seek(0, os.SEEK_END)
            if size == 0:
                return 0
            start = _last_line_start(f, size)
            f.seek(start)
            tail = f.read()
            complete = tail.endswith(b"\n")
            try:
                if tail.strip():
                    json.loads(tail)
                valid = True
            except ValueError:  # JSONDecodeError, UnicodeDecodeError
                valid = False
            if valid:
                if not complete:
                    f.write(b"\n")
                    f.flush()
                    os.fsync(f.fileno())
                return 0
            torn = path.with_name(path.name + ".torn")
            with torn.open("ab") as t:
                t.write(tail if complete else tail + b"\n")
                t.flush()
                os.fsync(t.fileno())
            f.truncate(start)
            f.flush()
            os.fsync(f.fileno())
        finally:
            _lock(f, False)
    warnings.warn(f"{path}: dropped a torn last line ({len(tail)} bytes, kept in {torn.name}) left by an "
                  f"interrupted run", stacklevel=2)
    return len(tail)


def open_append(path: Path | str) -> TextIO:
    """:func:`heal` the JSONL file ``path``, then open it for appending (``with open_append(p) as f:``)."""
    heal(path)
    return Path(path).open("a")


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
