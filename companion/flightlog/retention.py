"""Flight-log retention on a companion board: keep the newest files within a count and a size."""

from __future__ import annotations

import logging
import os
from pathlib import Path

__all__ = ["prune_logs"]

_log = logging.getLogger("companion.flightlog")


def prune_logs(directory: str | Path, keep_n: int, keep_gb: float, pattern: str = "*.mcap") -> list[Path]:
    """Delete the oldest flight logs so that at most ``keep_n`` files and ``keep_gb`` GB remain.

    Parameters
    ----------
    directory : str or Path
    keep_n : int
        Files kept, at most.
    keep_gb : float
        Total size kept, at most, GB (1e9 bytes).
    pattern : str
        Glob of the files considered.

    Returns
    -------
    list of Path
        The deleted files (errors deleting a file are logged and skipped).
    """
    files = []
    for p in Path(directory).glob(pattern):
        try:
            st = p.stat()
        except OSError:
            continue
        files.append((st.st_mtime, st.st_size, p))
    files.sort(reverse=True)  # newest first
    kept_n, kept_bytes, deleted = 0, 0, []
    limit = keep_gb * 1e9
    for _, size, p in files:
        if kept_n < keep_n and kept_bytes + size <= limit:
            kept_n += 1
            kept_bytes += size
            continue
        try:
            os.remove(p)
            deleted.append(p)
        except OSError as e:
            _log.warning("cannot delete old flight log %s: %s", p, e)
    return deleted
