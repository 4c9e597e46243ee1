"""Atomic, durable file writes: a reader sees the old file or the new one, never half of one.

A write goes to a temporary file beside the target, named for the writing process
(``.<name>.<pid>.<random>.tmp``), is synced, renamed over the target, and the folder is synced so
the rename itself survives a crash. A process killed before the rename leaves its temporary
file; :func:`clean_orphans` removes those whose process is gone.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path

_TMP = re.compile(r"^\..+\.(\d+)\.[^.]+\.tmp$")


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; results and weights are for everyone to read
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def atomic_write_json(path: str | os.PathLike, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: str | os.PathLike):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def pid_alive(pid: int) -> bool:
    """Whether a process with this PID runs now (someone else's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


def clean_orphans(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporary files in ``folder`` whose writing process no longer runs; return them.

    Also those of the old naming (no PID) and of this very process, which is not writing while it
    cleans.
    """
    folder = Path(folder)
    removed = []
    if not folder.is_dir():
        return removed
    for path in folder.glob(".*.tmp"):
        match = _TMP.match(path.name)
        pid = int(match.group(1)) if match else None
        if pid is None or pid == os.getpid() or not pid_alive(pid):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed
