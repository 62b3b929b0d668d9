"""The flight log's file: one MCAP file, crash-safe, that never raises into the mission loop.

:class:`McapFile` opens the file (or, in a folder, a new ``<uav_name>-<UTC time>-seed<seed>.mcap``), writes
the mission's metadata, flushes the open chunk from a background thread every ``flush_s`` of wall time when
something was logged, and counts every error instead of raising it: a file that cannot be opened or written
leaves the mission flying without a log. :class:`~companion.flightlog.writer.FlightLog` builds its channels
and messages on it.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import threading
import time
import weakref
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import foxglove

from companion.flightlog.messages import flatten, jsonable

__all__ = ["McapFile"]

_log = logging.getLogger("companion.flightlog")

# ---------------------------------------------------------------------------------------------------------
# foxglove's sink errors: it reports a failed write through Python logging ("foxglove.log_sink_set"), then
# repeats "AttemptedWriteAfterFailure" for every later message. The filter below keeps the first report,
# drops the repeats, and asks every open file to check its writer at its next call.

_LIVE: weakref.WeakSet[McapFile] = weakref.WeakSet()


class _SinkErrorFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if "error logging message" not in text:
            return True
        for flog in list(_LIVE):
            flog._check_pending = True
        return "AttemptedWriteAfterFailure" not in text


_FILTER = _SinkErrorFilter()


def _install_filter() -> None:
    lg = logging.getLogger("foxglove.log_sink_set")
    if _FILTER not in lg.filters:
        lg.addFilter(_FILTER)


def _mission_file(directory: Path, uav_name: str, seed: int) -> Path:
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    base = f"{uav_name}-{stamp}-seed{seed}"
    path = directory / f"{base}.mcap"
    k = 1
    while path.exists():
        path = directory / f"{base}-{k}.mcap"
        k += 1
    return path


class McapFile:
    """One MCAP file written crash-safe, its errors counted and never raised (a context manager).

    Parameters
    ----------
    path_or_dir : str or Path
        The ``.mcap`` file to create, or a folder in which ``<uav_name>-<UTC time>-seed<seed>.mcap`` is
        created (a path without the ``.mcap`` suffix is a folder). Folders are created.
    uav_name : str
        Prefix of the file name in a folder.
    seed : int
        The mission's seed (in the file name in a folder).
    flush_s : float
        Wall-time period of the background flush, s.

    Attributes
    ----------
    path : Path or None
        The file (``None`` until resolved when the folder could not be created).
    faults : collections.Counter
        Write faults by kind: ``open``, ``write``, ``encode``.
    dropped : int
        Messages dropped because the writer had failed.
    """

    def __init__(self, path_or_dir: str | Path, uav_name: str, seed: int, flush_s: float) -> None:
        self.faults: Counter[str] = Counter()
        self.dropped = 0
        self.flush_s = float(flush_s)
        self.last_t_s = 0.0
        self.closed = False
        self._check_pending = False
        self._dirty = False
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._reported: set[tuple[str, type]] = set()
        self._writer: Any = None
        self.path: Path | None = None

        _install_filter()
        _LIVE.add(self)
        target = Path(path_or_dir)
        self.path = target
        try:
            if target.suffix == ".mcap":
                target.parent.mkdir(parents=True, exist_ok=True)
                self.path = target
            else:
                target.mkdir(parents=True, exist_ok=True)
                self.path = _mission_file(target, uav_name, seed)
            self._ctx = foxglove.Context()
            self._writer = foxglove.open_mcap(str(self.path), context=self._ctx, allow_overwrite=True)
        except Exception as e:  # never raise into the mission: fly without a log
            self._fault("open", e)
            self._writer = None
            self._ctx = foxglove.Context()

    def _start(self, config_dict: Mapping[str, Any], seed: int, version: str, uav_name: str) -> None:
        """Write the metadata (the configuration, the mission) and start the background flush; once the
        channels are made."""
        if self._writer is not None:
            flat = flatten(config_dict)
            mission = {"seed": str(seed), "version": str(version), "uav_name": uav_name,
                       "start_wall_utc": _dt.datetime.now(_dt.UTC).isoformat()}
            try:
                self._writer.write_metadata("config", flat)
                self._writer.write_metadata("mission", mission)
                now_ns = time.time_ns()
                self._writer.attach(log_time=now_ns, create_time=now_ns, name="config.json",
                                    media_type="application/json",
                                    data=json.dumps(jsonable(config_dict), indent=1).encode())
                self._writer.flush()
            except Exception as e:
                self._fail("write", e)
        self._flusher = threading.Thread(target=self._flush_loop, name="flightlog-flush", daemon=True)
        self._flusher.start()

    @property
    def ok(self) -> bool:
        """True while the file is being written."""
        return self._writer is not None and not self.closed

    def _fault(self, kind: str, exc: BaseException) -> None:
        self.faults[kind] += 1
        if (kind, type(exc)) not in self._reported:
            self._reported.add((kind, type(exc)))
            _log.error("flight log %s: %s error: %s (the mission goes on without it)", self.path, kind, exc)

    def _fail(self, kind: str, exc: BaseException) -> None:
        """Count the fault and retire the writer (it cannot write after a failed write)."""
        self._fault(kind, exc)
        with self._lock:
            w, self._writer = self._writer, None
            if w is not None:
                # an explicit close (its error is already counted): a failed writer dropped at exit panics
                with contextlib.suppress(Exception):
                    w.close()

    def _begin(self, t_s: float) -> bool:
        """Common entry of the log methods: False when the message must be dropped."""
        if self._writer is None or self.closed:
            self.dropped += 1
            return False
        if self._check_pending:
            self._check_pending = False
            self.flush()
            if self._writer is None:
                self.dropped += 1
                return False
        self.last_t_s = max(self.last_t_s, float(t_s))
        return True

    def flush(self) -> None:
        """Finish the current chunk and flush the file now (errors are counted, not raised)."""
        with self._lock:
            if self._writer is None:
                return
            try:
                self._writer.flush()
                self._dirty = False
            except Exception as e:
                self._fail("write", e)

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.flush_s):
            if self._dirty or self._check_pending:
                self._check_pending = False
                self.flush()

    def close(self) -> None:
        """Stop the flusher and finish the file (summary and indexes); errors are counted."""
        if self.closed:
            return
        self._stop.set()
        if self._flusher.is_alive() and self._flusher is not threading.current_thread():
            self._flusher.join(timeout=5.0)
        with self._lock:
            self.closed = True
            w, self._writer = self._writer, None
            if w is not None:
                try:
                    w.close()
                except Exception as e:
                    self._fault("write", e)
        _LIVE.discard(self)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
