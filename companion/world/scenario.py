"""The scenario's types: the hall, its obstacles as boxes, walls and doors, start poses and targets.

A :class:`Scenario` is what :func:`~companion.world.scenario_file.load_scenario` makes of a scenario file
(world frame: ENU, metres, z = 0 on the floor): every obstacle is one or more axis-aligned :class:`Box` in
:attr:`Scenario.boxes` (walls split into solid pieces around their doors, plus a lintel box over a door that
has one). :meth:`Scenario.starts_for` lays out the starts of a team larger than the file's list of starts.
Errors are :class:`ScenarioError`, whose message reads ``"<file>: <key> = <value>: <problem>"``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.errors import FileKeyError

__all__ = [
    "Box",
    "Door",
    "Hall",
    "Scenario",
    "ScenarioError",
    "StartPose",
    "Target",
    "Wall",
]

_EPS = 1e-9


class ScenarioError(FileKeyError):
    """An invalid scenario file or request (e.g. more starts than the start line holds)."""


@dataclass(frozen=True)
class Hall:
    """The hall's inner bounds; the floor is z = 0, the ceiling z = ``ceiling_m``."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float
    ceiling_m: float

    @property
    def width_m(self) -> float:
        """Extent along x, metres."""
        return self.x_max_m - self.x_min_m

    @property
    def depth_m(self) -> float:
        """Extent along y, metres."""
        return self.y_max_m - self.y_min_m

    def contains(self, x_m: float, y_m: float, z_m: float | None = None) -> bool:
        """True when (x, y[, z]) lies strictly inside the hall."""
        inside = self.x_min_m < x_m < self.x_max_m and self.y_min_m < y_m < self.y_max_m
        if z_m is not None:
            inside = inside and 0.0 < z_m < self.ceiling_m
        return inside


@dataclass(frozen=True)
class Box:
    """An axis-aligned solid box, ``min_m`` and ``max_m`` are (x, y, z) corners in metres."""

    name: str
    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]
    kind: str = "obstacle"

    @property
    def height_m(self) -> float:
        """Top of the box above the floor, metres."""
        return self.max_m[2]

    @property
    def on_floor(self) -> bool:
        """True when the box stands on the floor (it hides floor area)."""
        return self.min_m[2] <= _EPS

    def distance_m(self, point_m: Sequence[float]) -> float:
        """Euclidean distance from a point (3,) to the box, 0 inside.

        d = || max(min - p, 0, p - max) ||  (component-wise)
        """
        p = np.asarray(point_m, dtype=float)
        lo = np.asarray(self.min_m)
        hi = np.asarray(self.max_m)
        gap = np.maximum(np.maximum(lo - p, 0.0), p - hi)
        return float(np.linalg.norm(gap))

    def distance_xy_m(self, x_m: float, y_m: float) -> float:
        """Horizontal distance from (x, y) to the box's footprint, 0 inside it."""
        gx = max(self.min_m[0] - x_m, 0.0, x_m - self.max_m[0])
        gy = max(self.min_m[1] - y_m, 0.0, y_m - self.max_m[1])
        return math.hypot(gx, gy)


@dataclass(frozen=True)
class Door:
    """A gap of ``width_m`` in a wall centred at ``center_m`` (x, y); ``lintel_m`` None = full height."""

    name: str
    center_m: tuple[float, float]
    width_m: float
    lintel_m: float | None = None


@dataclass(frozen=True)
class Wall:
    """An axis-aligned wall segment from ``start_m`` to ``end_m`` (x, y), floor to ``height_m``."""

    name: str
    start_m: tuple[float, float]
    end_m: tuple[float, float]
    thickness_m: float
    height_m: float
    doors: tuple[Door, ...] = ()

    @property
    def axis(self) -> int:
        """0 when the wall runs along x, 1 when it runs along y."""
        return 0 if abs(self.start_m[1] - self.end_m[1]) <= _EPS else 1


@dataclass(frozen=True)
class StartPose:
    """A UAV start pose: position in metres (ENU) and yaw in radians (0 = +x, pi/2 = +y)."""

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float


@dataclass(frozen=True)
class Target:
    """A target: an AprilTag 36h11 lying on the floor at (x, y)."""

    name: str
    x_m: float
    y_m: float
    tag_id: int
    tag_size_m: float = 0.3


@dataclass(frozen=True)
class Scenario:
    """A loaded, validated scenario (the file format: :mod:`companion.world.scenario_file`).

    ``network_table`` is the file's ``[network]`` table as it is (only checked to be a table), None without one:
    the companion does not use it; the simulator harness reads it into its network emulator's specification.
    """

    name: str
    source: Path
    hall: Hall
    boxes: tuple[Box, ...]
    starts: tuple[StartPose, ...]
    targets: dict[str, Target] = field(hash=False)
    cell_size_m: float = 1.0
    voxel_m: float = 0.05
    walls: tuple[Wall, ...] = ()
    description: str = ""
    tag_family: str = "tag36h11"
    network_table: dict[str, Any] | None = field(default=None, hash=False)

    def starts_for(
        self, n_uavs: int, spacing_m: float = 1.0, clearance_m: float = 0.5, step_m: float = 0.01
    ) -> list[StartPose]:
        """Start poses for ``n_uavs`` UAVs.

        The first ``len(starts)`` UAVs get the scenario's starts. Extra UAVs are laid out on the
        start line (the first start's y, z and yaw), deterministically:

        1. the free part of the line is the set of x (sampled every ``step_m``) inside the hall
           and at least ``clearance_m`` (3-D point-to-box distance) from every obstacle and from
           the outer walls; it is a union of intervals, which the existing starts split further;
        2. each piece [L, R] holds m extra UAVs evenly spaced at gap g, an end that is a start
           being kept at g from it, a free end (an obstacle's clearance limit) taking a UAV::

               g = (R - L) / (m + 1)   both ends are starts
               g = (R - L) / m         one end is a start
               g = (R - L) / (m - 1)   both ends free (m = 1: centre of the piece, g = inf)

        3. extras are added one at a time to the piece whose gap after the addition is largest
           (ties: the piece further west), which maximises the smallest gap;
        4. the layout is accepted when every extra start is >= ``spacing_m`` from every other.

        Parameters
        ----------
        n_uavs : int
            Number of UAVs, >= 1.
        spacing_m : float
            Minimum distance between an extra start and every other start, metres.
        clearance_m : float
            Minimum distance of an extra start from obstacles and walls, metres.
        step_m : float
            Sampling step of the start line when finding its free part, metres.

        Returns
        -------
        list of StartPose
            ``n_uavs`` poses, the scenario's own first, then the extras west to east.

        Raises
        ------
        ScenarioError
            When ``n_uavs`` < 1 or the extra starts cannot fit.
        """
        if isinstance(n_uavs, bool) or not isinstance(n_uavs, int) or n_uavs < 1:
            raise ScenarioError(self.source, "starts_for(n_uavs)", n_uavs, "must be an integer >= 1")
        chosen = list(self.starts[:n_uavs])
        if n_uavs <= len(self.starts):
            return chosen
        line = self.starts[0]
        hall = self.hall
        n_extra = n_uavs - len(self.starts)

        def fail(detail: str) -> ScenarioError:
            return ScenarioError(
                self.source,
                "starts_for(n_uavs)",
                n_uavs,
                f"cannot fit {n_extra} extra UAVs on the start line y = {line.y_m:.2f} m with "
                f"{spacing_m:.2f} m spacing and {clearance_m:.2f} m clearance: {detail}",
            )

        # 1. free intervals of the start line (the floor is no obstacle: UAVs take off from it)
        pieces: list[tuple[float, float, bool, bool]] = []  # (L, R, L is a start, R is a start)
        if hall.y_min_m + clearance_m <= line.y_m <= hall.y_max_m - clearance_m:
            xs = np.arange(hall.x_min_m + clearance_m, hall.x_max_m - clearance_m + _EPS, step_m)
            free = np.ones(xs.shape, dtype=bool)
            for b in self.boxes:
                gx = np.maximum(np.maximum(b.min_m[0] - xs, 0.0), xs - b.max_m[0])
                gy = max(b.min_m[1] - line.y_m, 0.0, line.y_m - b.max_m[1])
                gz = max(b.min_m[2] - line.z_m, 0.0, line.z_m - b.max_m[2])
                free &= np.sqrt(gx**2 + gy**2 + gz**2) >= clearance_m
            on_line = sorted(
                s.x_m for s in self.starts if abs(s.y_m - line.y_m) <= _EPS and abs(s.z_m - line.z_m) <= _EPS
            )
            idx = np.flatnonzero(free)
            if idx.size:
                breaks = np.flatnonzero(np.diff(idx) > 1)
                run_starts = np.concatenate([[idx[0]], idx[breaks + 1]])
                run_ends = np.concatenate([idx[breaks], [idx[-1]]])
                for i0, i1 in zip(run_starts, run_ends, strict=True):
                    lo, hi = float(xs[i0]), float(xs[i1])
                    cuts = [x for x in on_line if lo - _EPS <= x <= hi + _EPS]
                    bounds = [(lo, False), *[(x, True) for x in cuts], (hi, False)]
                    for (a, a_start), (b_, b_start) in itertools.pairwise(bounds):
                        if b_ - a > _EPS or not (a_start or b_start):
                            pieces.append((a, b_, a_start, b_start))

        def gap(piece: tuple[float, float, bool, bool], m: int) -> float:
            length = piece[1] - piece[0]
            anchored = int(piece[2]) + int(piece[3])
            if anchored == 2:
                return length / (m + 1)
            if anchored == 1:
                return length / m
            return math.inf if m == 1 else length / (m - 1)

        def positions(piece: tuple[float, float, bool, bool], m: int) -> list[float]:
            lo, hi, lo_start, hi_start = piece
            if m == 0:
                return []
            if not lo_start and not hi_start:
                if m == 1:
                    return [0.5 * (lo + hi)]
                g = (hi - lo) / (m - 1)
                return [lo + g * k for k in range(m)]
            g = gap(piece, m)
            if lo_start:
                return [lo + g * (k + 1) for k in range(m)]
            return [hi - g * (k + 1) for k in range(m)][::-1]

        # 3. greedy allocation maximising the smallest gap
        counts = [0] * len(pieces)
        for _ in range(n_extra):
            best, best_g = -1, -math.inf
            for k, pc in enumerate(pieces):
                g = gap(pc, counts[k] + 1)
                if g > best_g + _EPS:
                    best, best_g = k, g
            if best < 0 or best_g < spacing_m - _EPS:
                raise fail(f"the smallest gap would be {max(best_g, 0.0):.2f} m")
            counts[best] += 1
        extra_x = sorted(x for pc, m in zip(pieces, counts, strict=True) for x in positions(pc, m))

        # 4. verification against every start (including ones off the line)
        placed = [(s.x_m, s.y_m, s.z_m) for s in self.starts]
        for x in extra_x:
            p = (round(x, 6), line.y_m, line.z_m)
            near = min(math.dist(p, q) for q in placed)
            if near < spacing_m - 1e-6:
                raise fail(f"x = {p[0]:.2f} m would be {near:.2f} m from another start")
            placed.append(p)
            chosen.append(StartPose(p[0], line.y_m, line.z_m, line.yaw_rad))
        return chosen

    @property
    def n_starts(self) -> int:
        """Number of start poses in the file."""
        return len(self.starts)
