"""Which code made a result: the git commit, whether the library had uncommitted changes, and a
fingerprint of the library's source.

The fingerprint is a sha256 over the library's Python files, except those that only present
results (:data:`PRESENTATION`: the report, the figures, the dissertation's numbers, the command
line, verification), which cannot change a number. Two results with the same fingerprint were
made by the same code; a result whose fingerprint is not the current one was made by other code,
and only a rerun (``python -m cnaplib verify``) can tell whether that code still gives it.
"""

from __future__ import annotations

import functools
import hashlib
import subprocess
from pathlib import Path

LIBRARY_DIR = Path(__file__).resolve().parent.parent
"""the cnaplib package folder"""
PRESENTATION = ("report.py", "code_report.py", "figures.py", "learning_curves.py", "render.py", "explorer.py", "paper.py", "stats.py", "verdicts.py", "__main__.py", "experiments/verify.py")
"""library files (relative to :data:`LIBRARY_DIR`) left out of the fingerprint"""


def source_fingerprint(library_dir: Path = LIBRARY_DIR) -> str:
    """sha256 over the path and bytes of every library .py file outside :data:`PRESENTATION`."""
    digest = hashlib.sha256()
    for path in sorted(library_dir.rglob("*.py")):
        relative = path.relative_to(library_dir).as_posix()
        if relative in PRESENTATION:
            continue
        digest.update(relative.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _git(*args: str, cwd: Path = LIBRARY_DIR) -> str | None:
    """git's stdout, or None where git or a repository is not there."""
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def git_state() -> dict:
    """``{"commit": HEAD's sha or None, "dirty": whether the library differs from it (or None)}``.

    Dirty looks at the library only: new result files in ``results/`` do not make code dirty.
    """
    commit = _git("rev-parse", "HEAD")
    if commit is None:
        return {"commit": None, "dirty": None}
    status = _git("status", "--porcelain", "--", ".")
    return {"commit": commit.strip(), "dirty": bool(status and status.strip())}


@functools.lru_cache(maxsize=None)
def code_identity() -> dict:
    """What a result file records under ``"code"``: fingerprint, commit and dirty flag.

    Cached for the life of the process: a sweep's results all name the code it started with.
    """
    return {"fingerprint": source_fingerprint(), **git_state()}


def first_commits(folder: Path) -> dict[str, str]:
    """File name -> the short sha of the commit that first added it under ``folder`` (git's log).

    For results written before results recorded their code: the commit that added a file is the
    latest code that can have made it.
    """
    log = _git("log", "--diff-filter=A", "--format=%x00%h", "--name-only", "--", ".", cwd=folder) if folder.is_dir() else None
    out: dict[str, str] = {}
    for entry in (log or "").split("\0")[1:]:
        sha, *names = entry.strip().split("\n")
        for name in names:
            out[Path(name).name] = sha  # git lists newest first: the oldest addition wins
    return out
