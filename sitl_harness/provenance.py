"""Which code ran: the project's git commit, also recorded per mission, so that no result mixes code versions
unseen (a campaign resumed after a change, a report written from another checkout)."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

__all__ = ["UNKNOWN_COMMIT", "code_commit"]

#: What :func:`code_commit` returns outside a git checkout (an installed copy).
UNKNOWN_COMMIT = "unknown (not a git checkout)"
_ROOT = Path(__file__).resolve().parents[1]


@functools.cache
def code_commit(root: Path = _ROOT) -> str:
    """The git commit of the checkout at ``root`` (this project's by default), with ``" + changes"`` when its
    tracked files differ from it, or :data:`UNKNOWN_COMMIT`. Asked once per process."""

    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10,
                                  check=True).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    commit = git("rev-parse", "HEAD")
    if not commit:
        return UNKNOWN_COMMIT
    return commit + (" + changes" if git("status", "--porcelain", "--untracked-files=no") else "")
