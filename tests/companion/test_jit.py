"""CompileWatch: numba compilations as they happen (a cache miss), outermost ones only."""

from __future__ import annotations

import numba

from companion.jit import CompileWatch


def test_each_outermost_compilation_is_reported_once_with_its_name() -> None:
    @numba.njit
    def inner(x):  # compiled while `outer` is: one report, under outer's name
        return x + 1

    @numba.njit
    def outer(x):
        return inner(x) * 2

    seen: list[tuple[str, float]] = []
    with CompileWatch(lambda name, s: seen.append((name, s))) as watch:
        assert outer(1) == 4
        assert outer(2) == 6  # compiled already
        assert outer(1.5) == 5.0  # a new signature
    outer(3j)  # after the watch: not seen
    assert watch.compiled == 2 and [name.rsplit(".", 1)[-1] for name, _ in seen] == ["outer", "outer"]
    assert all(s > 0.0 for _, s in seen)
