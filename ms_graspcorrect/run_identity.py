"""Run identity of an output folder: the settings that determine its results, kept in ``run.json``.

A run writes its identity into its folder the first time; a later run into the same folder (a
resume, another process) must bring the same identity, so results made with other settings are
never mixed or silently replaced. ``run.json`` holds ``{"identity": ..., "package_version": ..., "git_revision": ...,
"created": ...}``; only ``identity`` is compared.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path


class RunMismatch(ValueError):
    """The folder holds a run whose identity differs from the one asked for; ``fields`` lists
    ``(name, recorded, asked)`` of each differing field."""

    def __init__(self, message: str, fields: list[tuple[str, object, object]] = ()):
        super().__init__(message)
        self.fields = list(fields)


def describe(fields: list[tuple[str, object, object]]) -> str:
    """``name: was X, now Y; ...`` for :attr:`RunMismatch.fields`."""
    return "; ".join(f"{k}: was {a!r}, now {b!r}" for k, a, b in fields)


def git_revision() -> str | None:
    """The commit of the source tree this package runs from (with ``+dirty`` for uncommitted
    changes), or ``None`` outside a git checkout (an installed wheel)."""
    import subprocess

    root = Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev.stdout.strip() + ("+dirty" if dirty else "")


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ms-graspcorrect")
    except PackageNotFoundError:
        return "unknown"


def file_digest(path: Path | str) -> str:
    """First 16 hex digits of the sha256 of the file's bytes (for checkpoints and data files)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


ABSENT = "<absent>"


def bytes_digest(data: bytes) -> str:
    """The same digest of bytes in memory."""
    return hashlib.sha256(data).hexdigest()[:16]


def differences(old: dict, new: dict) -> list[tuple[str, object, object]]:
    """``(name, old, new)`` of each field that differs, nested fields dotted, both sides as JSON
    reads them back (a tuple and the list it is stored as are equal); a missing field is
    ``"<absent>"``."""
    was, now = _flat(_as_json(old)), _flat(_as_json(new))
    return [(k, was.get(k, ABSENT), now.get(k, ABSENT)) for k in sorted(set(was) | set(now))
            if was.get(k, ABSENT) != now.get(k, ABSENT)]


def _as_json(d: dict) -> dict:
    return json.loads(json.dumps(d, default=str))


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def write_new(path: Path, record: dict, replace: bool = False) -> bool:
    """Write ``record`` to ``path`` atomically; unless ``replace``, only if ``path`` does not exist
    yet (returns False when another process made it first)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("w") as f:
        f.write(json.dumps(record, indent=1) + "\n")
        f.flush()
        os.fsync(f.fileno())
    try:
        if replace:
            os.replace(tmp, path)
            return True
        try:
            os.link(tmp, path)  # atomic create-if-absent: concurrent first runs cannot both win
        except FileExistsError:
            return False
        except OSError:  # a filesystem without hard links
            if path.exists():
                return False
            os.replace(tmp, path)
        return True
    finally:
        tmp.unlink(missing_ok=True)


def write_or_check(folder: Path | str, identity: dict, name: str = "run.json",
                   allow_new_fields: bool = False) -> dict:
    """Record ``identity`` in ``folder/name``, or check it against the one recorded there.

    Raises :class:`RunMismatch` naming each differing field (dotted for nested dicts) with its
    recorded and asked values. ``allow_new_fields``: fields the recorded identity lacks are
    accepted and added to the file. Returns the file's record."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    identity = json.loads(json.dumps(identity))  # tuples -> lists, as they will read back
    record = dict(identity=identity, package_version=package_version(), git_revision=git_revision(),
                  created=time.strftime("%Y-%m-%dT%H:%M:%S"))
    if not path.exists() and write_new(path, record, replace=False):
        return record
    try:
        old = json.loads(path.read_text())
        old_identity = old["identity"]
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as e:
        raise RunMismatch(f"{path} is not a readable run identity ({type(e).__name__}); use another --out "
                          f"folder, or delete {folder} to start over") from None
    was = _flat(old_identity)
    new_fields = [k for k in _flat(identity) if k not in was]
    fields = [f for f in differences(old_identity, identity) if not (allow_new_fields and f[0] in new_fields)]
    if fields:
        raise RunMismatch(f"{folder} holds a run with other settings ({describe(fields)}); use another --out "
                          f"folder, or delete {folder} to start over", fields)
    if new_fields:
        old["identity"] = _merge(old_identity, identity)
        write_new(path, old, replace=True)
    return old


def _merge(old: dict, new: dict) -> dict:
    out = dict(old)
    for k, v in new.items():
        out[k] = _merge(old[k], v) if isinstance(old.get(k), dict) and isinstance(v, dict) else old.get(k, v)
    return out
