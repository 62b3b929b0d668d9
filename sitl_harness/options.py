"""``argparse`` types of the harness's command lines: numbers within a range, ports, an image file.

Each option names its range once, here, and the commands that share an option share its type (``serve`` and
``run`` their world options, ``run`` and ``campaign`` ``--t-max-s``), so a bad value is refused by
``argparse`` before anything starts, with exit status 2 and a line naming the option and the value::

    sitl-harness serve: error: argument --speed: '0': must be > 0
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

__all__ = [
    "COUNT",
    "LIVE_PORT",
    "MAX_PORT",
    "NON_NEGATIVE",
    "PORT",
    "PORT_OR_ZERO",
    "POSITIVE",
    "SEED",
    "TEAM_SIZE",
    "T_MAX_S",
    "comma_separated",
    "image_file",
    "integer",
    "real",
    "time_window",
]

#: Highest UDP / TCP port.
MAX_PORT = 65535


def _bounds_problem(value: float, gt: float | None = None, ge: float | None = None, lt: float | None = None,
                    le: float | None = None) -> str | None:
    if gt is not None and not value > gt:
        return f"must be > {gt:g}"
    if ge is not None and not value >= ge:
        return f"must be >= {ge:g}"
    if lt is not None and not value < lt:
        return f"must be < {lt:g}"
    if le is not None and not value <= le:
        return f"must be <= {le:g}"
    return None


def real(*, gt: float | None = None, ge: float | None = None, lt: float | None = None,
         le: float | None = None) -> Callable[[str], float]:
    """A finite float within the bounds (``gt``: greater than, ``ge``: at least, ``lt``: less than, ``le``: at most).

    Returns
    -------
    callable(str) -> float
        The ``type=`` of an option; it raises :class:`argparse.ArgumentTypeError` naming the value and the range.
    """

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number")
        if problem := _bounds_problem(value, gt=gt, ge=ge, lt=lt, le=le):
            raise argparse.ArgumentTypeError(f"{text!r}: {problem}")
        return value

    return parse


def integer(*, ge: int | None = None, le: int | None = None) -> Callable[[str], int]:
    """A decimal integer within ``ge`` .. ``le`` (see :func:`real`)."""

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer") from None
        if problem := _bounds_problem(value, ge=ge, le=le):
            raise argparse.ArgumentTypeError(f"{text!r}: {problem}")
        return value

    return parse


_T = TypeVar("_T")


def comma_separated(parse: Callable[[str], _T]) -> Callable[[str], tuple[_T, ...]]:
    """A comma-separated list of one or more values, each parsed by ``parse`` (an option type of this module).

    Returns
    -------
    callable(str) -> tuple
        The ``type=`` of an option; it raises :class:`argparse.ArgumentTypeError` naming the first bad value.
    """

    def parse_list(text: str) -> tuple[_T, ...]:
        items = [item.strip() for item in text.split(",")]
        if not text.strip() or "" in items:
            raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated values, e.g. 1,2,3")
        return tuple(parse(item) for item in items)

    return parse_list


def time_window(text: str) -> tuple[float, float]:
    """``START:END``, s: two finite numbers (their order is the command's to check)."""
    start, sep, end = text.partition(":")
    if not sep:
        raise argparse.ArgumentTypeError(f"{text!r}: expected START:END in seconds, e.g. 10:190")
    parse = real()
    return parse(start), parse(end)


#: A quantity > 0 (a rate, a speed, a time-out, a range).
POSITIVE = real(gt=0.0)
#: A quantity >= 0 (a noise standard deviation, a duration where 0 means none).
NON_NEGATIVE = real(ge=0.0)
#: The mission time limit t_max, s: at least one decision period (the companions' ``mission.t_f_s``, 1 s).
T_MAX_S = real(ge=1.0)
#: A seed of the noise streams (numpy takes non-negative integers only).
SEED = integer(ge=0)
#: UAVs in a team: MAVLink system ids are 1 .. 255.
TEAM_SIZE = integer(ge=1, le=255)
#: How many of something, at least one (runs, workers).
COUNT = integer(ge=1)
#: A port that must be given.
PORT = integer(ge=1, le=MAX_PORT)
#: The live view's default TCP port (Foxglove's).
LIVE_PORT = 8765
#: A port, or 0 for none (or a free one, as the option says).
PORT_OR_ZERO = integer(ge=0, le=MAX_PORT)


def image_file(text: str) -> Path:
    """An image file to write (its extension names a format OpenCV writes), where no file stands on its way."""
    import cv2

    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r}: a folder, not an image file")
    if not cv2.haveImageWriter(str(path)):
        raise argparse.ArgumentTypeError(f"{text!r}: not an image file name (give an extension such as .png)")
    if blocked := next((p for p in path.parents if p.exists() and not p.is_dir()), None):
        raise argparse.ArgumentTypeError(f"{text!r}: {blocked} is a file, not a folder")
    return path
