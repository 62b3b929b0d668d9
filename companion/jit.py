"""numba compilations seen as they happen: what a mission must not do once its clock runs.

numba compiles a function the first time it is called with new argument types, unless its on-disk cache
(``cache=True``: next to the sources, or under ``NUMBA_CACHE_DIR``) has it; a cold cache makes the first
planner decision take a minute or more. A lockstep mission builds everything before its first commit
(:meth:`companion.mission.Mission.warm_up`); a compilation after that stalls a step by seconds, which is a
fault the harness counts against the mission's validity. :class:`CompileWatch` reports each one: numba's
``numba:compile`` event fires on a cache miss only, so loading a cached function is not reported::

    with CompileWatch(lambda name, s: print(f"{name} compiled in {s:.1f} s")) as watch:
        policy.decide(pose)
    print(watch.compiled)
"""

from __future__ import annotations

import time
from collections.abc import Callable
from types import TracebackType
from typing import Any

from numba.core import event

__all__ = ["CompileWatch"]


class CompileWatch(event.Listener):
    """Reports every numba compilation while installed (a context manager), outermost ones only.

    A compilation that compiles other functions on the way (a callee seen for the first time) is one
    report, under the outermost function's name, with the whole time.

    Parameters
    ----------
    on_compile : callable(name, duration_s), optional
        Called after each outermost compilation with the function's qualified name and its wall time, s.

    Attributes
    ----------
    compiled : int
        Outermost compilations seen so far.
    """

    def __init__(self, on_compile: Callable[[str, float], None] | None = None) -> None:
        self.on_compile = on_compile
        self.compiled = 0
        self._depth = 0
        self._start_s = 0.0

    def on_start(self, ev: event.Event) -> None:
        """numba's hook: a compilation starts."""
        if self._depth == 0:
            self._start_s = time.monotonic()
        self._depth += 1

    def on_end(self, ev: event.Event) -> None:
        """numba's hook: a compilation ended (also when it failed)."""
        self._depth -= 1
        if self._depth == 0:
            self.compiled += 1
            if self.on_compile is not None:
                self.on_compile(_name(ev.data), time.monotonic() - self._start_s)

    def __enter__(self) -> CompileWatch:
        event.register("numba:compile", self)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        event.unregister("numba:compile", self)


def _name(data: Any) -> str:
    """The compiled function's qualified name from the event's data (``{'dispatcher': ..., 'args': ...}``)."""
    dispatcher = data.get("dispatcher") if isinstance(data, dict) else None
    fn = getattr(dispatcher, "py_func", None)
    return getattr(fn, "__qualname__", None) or "a numba function"
