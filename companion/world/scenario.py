"""Scenario files: hall, obstacles, start poses and targets.

A scenario is a TOML file (read with :mod:`tomllib`) in the world frame (ENU, metres, z = 0 on
the floor). Its schema, every key checked (unknown keys are errors)::

    name = "scenario_one"                  # required, str
    description = "..."                    # optional, str
    tag_family = "tag36h11"                # optional, only "tag36h11" is supported

    [hall]                                 # required; outside these bounds everything is solid
    x_min_m, x_max_m, y_min_m, y_max_m, ceiling_m   # required floats

    [grid]                                 # optional
    cell_size_m = 1.0                      # exploration cell edge (default 1.0)
    voxel_m = 0.05                         # known-map voxel edge (default 0.05; at most MAX_VOXELS voxels)

    [[walls]]                              # optional, axis-aligned segments
    name, start_m = [x, y], end_m = [x, y], thickness_m, height_m (default: ceiling)
    [[walls.doors]]                        # optional, gaps cut out of the wall
    name (optional), center_m = [x, y] on the wall line, width_m, lintel_m (optional: wall
    strip kept from lintel_m up to the wall's height; omitted = full-height opening)

    [[pillars]]                            # optional
    name, center_m = [x, y], size_m = [sx, sy], height_m (default: ceiling)

    [[furniture]]                          # optional (sofas, tables, desks, shelves ...)
    name, kind, center_m = [x, y], size_m = [sx, sy], height_m

    [[starts]]                             # required, at least one
    position_m = [x, y, z], yaw_deg (default 90 = facing +y)

    [[targets]]                            # required, at least one
    name, position_m = [x, y] (or [x, y, 0.0]), tag_id (AprilTag 36h11 id), tag_size_m (default 0.3)

    [network]                              # optional: the emulated mesh network, kept as it is in
                                           # Scenario.network_table (the simulator harness reads it)

Every obstacle becomes one or more axis-aligned :class:`Box` in :attr:`Scenario.boxes`; walls are
split into solid pieces around their doors (plus a lintel box over a door with ``lintel_m``).

Errors are :class:`ScenarioError` whose message reads ``"<file>: <key> = <value>: <problem>"``
with a dotted key path such as ``targets.P1.tag_id``, ``starts[2]`` or
``walls.cross_wall.doors[1].width_m``.
"""

from __future__ import annotations

import itertools
import math
import tomllib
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
    "TableReader",
    "Target",
    "Wall",
    "load_scenario",
]

#: Number of tags in the AprilTag 36h11 family (valid ids are 0 .. 586).
TAG36H11_COUNT = 587
#: A start closer than this to an obstacle (3-D point-to-box distance) is rejected by the loader.
START_OBSTACLE_MIN_M = 0.15
#: Two starts closer than this (3-D distance) are rejected by the loader.
START_SEPARATION_MIN_M = 0.6
#: Most voxels a scenario's known map may have (scenario two: 10.5 million at 0.05 m; the harness's clearance field
#: takes about 14 bytes a voxel, so this bound is about 1.4 GB).
MAX_VOXELS = 100_000_000
_EPS = 1e-9


def _finite(x: float) -> bool:
    """Whether a TOML number is finite as a float (an integer of 309 digits or more overflows)."""
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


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
    """A loaded, validated scenario (see the module docstring for the file format).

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


# --------------------------------------------------------------------------------------------
# loading and validation
# --------------------------------------------------------------------------------------------

_MISSING = object()


class TableReader:
    """Typed, path-aware access to a TOML table of a scenario file; every error names file, key and value."""

    def __init__(self, source: Path) -> None:
        self.source = source

    def fail(self, key: str, value: Any, problem: str) -> ScenarioError:
        return ScenarioError(self.source, key, value, problem)

    def table(self, value: Any, key: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(key, value, f"expected a table, got {type(value).__name__}")
        return value

    def array_of_tables(self, value: Any, key: str) -> list[dict[str, Any]]:
        if not isinstance(value, list):
            raise self.fail(key, value, f"expected an array of tables, got {type(value).__name__}")
        for i, item in enumerate(value):
            self.table(item, f"{key}[{i}]")
        return value

    def keys(self, tab: dict[str, Any], path: str, required: set[str], optional: set[str]) -> None:
        for k, v in tab.items():
            if k not in required and k not in optional:
                where = f"{path}.{k}" if path else k
                allowed = ", ".join(sorted(required | optional))
                raise self.fail(where, v, f"unknown key (allowed: {allowed})")
        for k in sorted(required):
            if k not in tab:
                where = f"{path}.{k}" if path else k
                raise self.fail(where, None, "missing required key")

    def string(self, tab: dict[str, Any], k: str, path: str, default: Any = _MISSING) -> str:
        v = tab.get(k, default)
        if v is _MISSING:
            raise self.fail(f"{path}.{k}" if path else k, None, "missing required key")
        if not isinstance(v, str) or not v:
            raise self.fail(f"{path}.{k}" if path else k, v, "expected a non-empty string")
        return v

    def number(
        self,
        tab: dict[str, Any],
        k: str,
        path: str,
        default: Any = _MISSING,
        positive: bool = False,
    ) -> float:
        key = f"{path}.{k}" if path else k
        v = tab.get(k, default)
        if v is _MISSING:
            raise self.fail(key, None, "missing required key")
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(key, v, f"expected a number, got {type(v).__name__}")
        if not _finite(v):
            raise self.fail(key, v, "must be finite")
        if positive and v <= 0:
            raise self.fail(key, v, "must be > 0")
        return float(v)

    def integer(self, tab: dict[str, Any], k: str, path: str) -> int:
        key = f"{path}.{k}"
        v = tab.get(k, _MISSING)
        if v is _MISSING:
            raise self.fail(key, None, "missing required key")
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, v, f"expected an integer, got {type(v).__name__}")
        return v

    def vector(
        self, tab: dict[str, Any], k: str, path: str, lengths: tuple[int, ...], positive: bool = False
    ) -> tuple[float, ...]:
        key = f"{path}.{k}"
        v = tab.get(k, _MISSING)
        if v is _MISSING:
            raise self.fail(key, None, "missing required key")
        want = " or ".join(str(n) for n in lengths)
        if not isinstance(v, list) or len(v) not in lengths:
            raise self.fail(key, v, f"expected an array of {want} numbers")
        for x in v:
            if isinstance(x, bool) or not isinstance(x, int | float) or not _finite(x):
                raise self.fail(key, v, f"expected an array of {want} finite numbers")
            if positive and x <= 0:
                raise self.fail(key, v, "every component must be > 0")
        return tuple(float(x) for x in v)


def _label(items: list[dict[str, Any]], i: int, group: str) -> str:
    """``group.NAME`` when the i-th item has a string name, else ``group[i]``."""
    name = items[i].get("name")
    return f"{group}.{name}" if isinstance(name, str) and name else f"{group}[{i}]"


def _wall_boxes(wall: Wall) -> list[Box]:
    """Split a wall into solid boxes around its doors (and lintels over doors that have one)."""
    a = wall.axis
    across = wall.start_m[1 - a]
    lo = min(wall.start_m[a], wall.end_m[a])
    hi = max(wall.start_m[a], wall.end_m[a])
    half_t = 0.5 * wall.thickness_m

    def make(name: str, s0: float, s1: float, z0: float, z1: float, kind: str) -> Box:
        mn = [0.0, 0.0, z0]
        mx = [0.0, 0.0, z1]
        mn[a], mx[a] = s0, s1
        mn[1 - a], mx[1 - a] = across - half_t, across + half_t
        return Box(name, (mn[0], mn[1], mn[2]), (mx[0], mx[1], mx[2]), kind)

    boxes: list[Box] = []
    cursor = lo
    piece = 0
    for door in sorted(wall.doors, key=lambda d: d.center_m[a]):
        g0 = door.center_m[a] - 0.5 * door.width_m
        g1 = door.center_m[a] + 0.5 * door.width_m
        if g0 - cursor > _EPS:
            boxes.append(make(f"{wall.name}[{piece}]", cursor, g0, 0.0, wall.height_m, "wall"))
            piece += 1
        if door.lintel_m is not None:
            boxes.append(
                make(f"{wall.name}.{door.name}.lintel", g0, g1, door.lintel_m, wall.height_m, "lintel")
            )
        cursor = g1
    if hi - cursor > _EPS:
        boxes.append(make(f"{wall.name}[{piece}]", cursor, hi, 0.0, wall.height_m, "wall"))
    return boxes


def _footprint_box(name: str, kind: str, center: tuple[float, ...], size: tuple[float, ...], h: float) -> Box:
    cx, cy = center
    sx, sy = size
    return Box(name, (cx - sx / 2, cy - sy / 2, 0.0), (cx + sx / 2, cy + sy / 2, h), kind)


def _check_voxel_count(r: TableReader, hall: Hall, voxel_m: float) -> None:
    """The known map's grid, shaped as :class:`companion.world.KnownMap` shapes it, within :data:`MAX_VOXELS`."""
    extent_m = (hall.width_m, hall.depth_m, hall.ceiling_m)
    shape = [math.ceil(e / voxel_m - 1e-9) for e in extent_m]
    if math.prod(shape) > MAX_VOXELS:
        smallest_m = math.ceil(1000.0 * (math.prod(extent_m) / MAX_VOXELS) ** (1.0 / 3.0)) / 1000.0
        raise r.fail("grid.voxel_m", voxel_m, f"the known map would have {' x '.join(map(str, shape))} = "
                     f"{math.prod(shape):.3g} voxels, more than {MAX_VOXELS:,}: this hall needs "
                     f"grid.voxel_m >= {smallest_m:g}")


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        The TOML scenario file.

    Returns
    -------
    Scenario
        The validated scenario, obstacles expanded into boxes.

    Raises
    ------
    ScenarioError
        On unreadable TOML, unknown / missing / mistyped keys, non-positive sizes, starts or
        targets outside the hall or inside (starts: within 0.15 m of) an obstacle, starts closer
        than 0.6 m to each other, duplicate target names or tag ids, malformed walls or doors, a known
        map of more than :data:`MAX_VOXELS` voxels; and on a folder or a file that is not UTF-8.
    """
    source = Path(path)
    r = TableReader(source)
    try:
        with source.open("rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ScenarioError(source, "<file>", str(source), "file not found") from exc
    except IsADirectoryError as exc:
        raise ScenarioError(source, "<file>", str(source), "a folder, not a scenario file") from exc
    except OSError as exc:
        raise ScenarioError(source, "<file>", str(source), f"cannot read it: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(source, "<toml>", f"{exc.reason} at byte {exc.start}", "not valid TOML: not UTF-8"
                            ) from exc
    except ValueError as exc:  # tomllib.TOMLDecodeError, and an integer beyond Python's digit limit
        raise ScenarioError(source, "<toml>", str(exc), "not valid TOML") from exc

    r.keys(
        doc,
        "",
        {"name", "hall", "starts", "targets"},
        {"description", "tag_family", "grid", "walls", "pillars", "furniture", "network"},
    )
    name = r.string(doc, "name", "")
    description = r.string(doc, "description", "", default="-") if "description" in doc else ""
    tag_family = r.string(doc, "tag_family", "", default="tag36h11")
    if tag_family != "tag36h11":
        raise r.fail("tag_family", tag_family, "only 'tag36h11' is supported")

    # hall
    ht = r.table(doc["hall"], "hall")
    hall_keys = {"x_min_m", "x_max_m", "y_min_m", "y_max_m", "ceiling_m"}
    r.keys(ht, "hall", hall_keys, set())
    xmn, xmx = r.number(ht, "x_min_m", "hall"), r.number(ht, "x_max_m", "hall")
    ymn, ymx = r.number(ht, "y_min_m", "hall"), r.number(ht, "y_max_m", "hall")
    ceil = r.number(ht, "ceiling_m", "hall", positive=True)
    if xmx <= xmn:
        raise r.fail("hall.x_max_m", xmx, f"must exceed hall.x_min_m = {xmn}")
    if ymx <= ymn:
        raise r.fail("hall.y_max_m", ymx, f"must exceed hall.y_min_m = {ymn}")
    hall = Hall(xmn, xmx, ymn, ymx, ceil)

    # grid
    cell, voxel = 1.0, 0.05
    if "grid" in doc:
        gt = r.table(doc["grid"], "grid")
        r.keys(gt, "grid", set(), {"cell_size_m", "voxel_m"})
        cell = r.number(gt, "cell_size_m", "grid", default=1.0, positive=True)
        voxel = r.number(gt, "voxel_m", "grid", default=0.05, positive=True)
        if voxel > cell:
            raise r.fail("grid.voxel_m", voxel, f"must not exceed grid.cell_size_m = {cell}")
    _check_voxel_count(r, hall, voxel)

    boxes: list[Box] = []
    names: dict[str, str] = {}

    def register(obj_name: str, key: str) -> None:
        if obj_name in names:
            raise r.fail(f"{key}.name", obj_name, f"duplicate obstacle name (first at {names[obj_name]})")
        names[obj_name] = key

    def check_height(h: float, key: str) -> None:
        if h > ceil + _EPS:
            raise r.fail(key, h, f"exceeds hall.ceiling_m = {ceil}")

    # walls
    walls: list[Wall] = []
    wall_items = r.array_of_tables(doc.get("walls", []), "walls")
    for i, wt in enumerate(wall_items):
        p = _label(wall_items, i, "walls")
        r.keys(wt, p, {"name", "start_m", "end_m", "thickness_m"}, {"height_m", "doors"})
        wname = r.string(wt, "name", p)
        register(wname, p)
        s = r.vector(wt, "start_m", p, (2,))
        e = r.vector(wt, "end_m", p, (2,))
        thick = r.number(wt, "thickness_m", p, positive=True)
        height = r.number(wt, "height_m", p, default=ceil, positive=True)
        check_height(height, f"{p}.height_m")
        if abs(s[0] - e[0]) > _EPS and abs(s[1] - e[1]) > _EPS:
            raise r.fail(f"{p}.end_m", list(e), f"wall must be axis-aligned (start_m = {list(s)})")
        length = math.hypot(e[0] - s[0], e[1] - s[1])
        if length <= _EPS:
            raise r.fail(f"{p}.end_m", list(e), "wall length must be > 0")
        a = 0 if abs(s[1] - e[1]) <= _EPS else 1
        lo, hi = min(s[a], e[a]), max(s[a], e[a])
        doors: list[Door] = []
        door_items = r.array_of_tables(wt.get("doors", []), f"{p}.doors")
        for j, dt in enumerate(door_items):
            dp = f"{p}.doors[{j}]"
            r.keys(dt, dp, {"center_m", "width_m"}, {"name", "lintel_m"})
            dname = r.string(dt, "name", dp, default=f"door{j}")
            c = r.vector(dt, "center_m", dp, (2,))
            w = r.number(dt, "width_m", dp, positive=True)
            lintel = None
            if "lintel_m" in dt:
                lintel = r.number(dt, "lintel_m", dp, positive=True)
                if lintel >= height:
                    raise r.fail(f"{dp}.lintel_m", lintel, f"must be below the wall height {height}")
            if abs(c[1 - a] - s[1 - a]) > _EPS:
                raise r.fail(f"{dp}.center_m", list(c), "door centre is not on the wall line")
            if c[a] - w / 2 < lo - _EPS or c[a] + w / 2 > hi + _EPS:
                raise r.fail(f"{dp}.width_m", w, "door extends beyond the wall's ends")
            for other in doors:
                if abs(other.center_m[a] - c[a]) < (other.width_m + w) / 2 - _EPS:
                    raise r.fail(f"{dp}.center_m", list(c), f"door overlaps door {other.name!r}")
            doors.append(Door(dname, (c[0], c[1]), w, lintel))
        wall = Wall(wname, (s[0], s[1]), (e[0], e[1]), thick, height, tuple(doors))
        walls.append(wall)
        boxes.extend(_wall_boxes(wall))

    # pillars
    pillar_items = r.array_of_tables(doc.get("pillars", []), "pillars")
    for i, pt in enumerate(pillar_items):
        p = _label(pillar_items, i, "pillars")
        r.keys(pt, p, {"name", "center_m", "size_m"}, {"height_m"})
        pname = r.string(pt, "name", p)
        register(pname, p)
        c = r.vector(pt, "center_m", p, (2,))
        sz = r.vector(pt, "size_m", p, (2,), positive=True)
        h = r.number(pt, "height_m", p, default=ceil, positive=True)
        check_height(h, f"{p}.height_m")
        boxes.append(_footprint_box(pname, "pillar", c, sz, h))

    # furniture
    furn_items = r.array_of_tables(doc.get("furniture", []), "furniture")
    for i, ft in enumerate(furn_items):
        p = _label(furn_items, i, "furniture")
        r.keys(ft, p, {"name", "kind", "center_m", "size_m", "height_m"}, set())
        fname = r.string(ft, "name", p)
        register(fname, p)
        kind = r.string(ft, "kind", p)
        c = r.vector(ft, "center_m", p, (2,))
        sz = r.vector(ft, "size_m", p, (2,), positive=True)
        h = r.number(ft, "height_m", p, positive=True)
        check_height(h, f"{p}.height_m")
        boxes.append(_footprint_box(fname, kind, c, sz, h))

    # starts
    start_items = r.array_of_tables(doc["starts"], "starts")
    if not start_items:
        raise r.fail("starts", [], "at least one start is required")
    starts: list[StartPose] = []
    for i, st in enumerate(start_items):
        p = f"starts[{i}]"
        r.keys(st, p, {"position_m"}, {"yaw_deg"})
        x, y, z = r.vector(st, "position_m", p, (3,))
        yaw_deg = r.number(st, "yaw_deg", p, default=90.0)
        if not hall.contains(x, y, z):
            raise r.fail(p, [x, y, z], "start is outside the hall")
        for b in boxes:
            d = b.distance_m((x, y, z))
            if d < START_OBSTACLE_MIN_M:
                where = "inside" if d == 0.0 else f"{d:.3f} m from"
                raise r.fail(
                    p, [x, y, z], f"start is {where} obstacle {b.name!r} (minimum {START_OBSTACLE_MIN_M} m)"
                )
        for j, other in enumerate(starts):
            d = math.dist((x, y, z), (other.x_m, other.y_m, other.z_m))
            if d < START_SEPARATION_MIN_M:
                raise r.fail(
                    p, [x, y, z], f"start overlaps starts[{j}] ({d:.3f} m < {START_SEPARATION_MIN_M} m)"
                )
        starts.append(StartPose(x, y, z, math.radians(yaw_deg)))

    # targets
    target_items = r.array_of_tables(doc["targets"], "targets")
    if not target_items:
        raise r.fail("targets", [], "at least one target is required")
    targets: dict[str, Target] = {}
    tag_owner: dict[int, str] = {}
    for i, tt in enumerate(target_items):
        p = _label(target_items, i, "targets")
        r.keys(tt, p, {"name", "position_m", "tag_id"}, {"tag_size_m"})
        tname = r.string(tt, "name", f"targets[{i}]")
        if tname in targets:
            raise r.fail(f"targets[{i}].name", tname, "duplicate target name")
        pos = r.vector(tt, "position_m", p, (2, 3))
        if len(pos) == 3 and abs(pos[2]) > _EPS:
            raise r.fail(f"{p}.position_m", list(pos), "targets lie on the floor: z must be 0")
        tx, ty = pos[0], pos[1]
        tag_id = r.integer(tt, "tag_id", p)
        if not 0 <= tag_id < TAG36H11_COUNT:
            raise r.fail(f"{p}.tag_id", tag_id, f"not a tag36h11 id (0..{TAG36H11_COUNT - 1})")
        if tag_id in tag_owner:
            raise r.fail(f"{p}.tag_id", tag_id, f"duplicate tag id (also targets.{tag_owner[tag_id]})")
        tag_size = r.number(tt, "tag_size_m", p, default=0.3, positive=True)
        if not hall.contains(tx, ty):
            raise r.fail(p, [tx, ty], "target is outside the hall")
        for b in boxes:
            if b.on_floor and b.distance_xy_m(tx, ty) <= 0.0:
                raise r.fail(p, [tx, ty], f"target is inside obstacle {b.name!r}")
        targets[tname] = Target(tname, tx, ty, tag_id, tag_size)
        tag_owner[tag_id] = tname

    return Scenario(
        name=name,
        source=source,
        hall=hall,
        boxes=tuple(boxes),
        starts=tuple(starts),
        targets=targets,
        cell_size_m=cell,
        voxel_m=voxel,
        walls=tuple(walls),
        description=description,
        tag_family=tag_family,
        network_table=r.table(doc["network"], "network") if "network" in doc else None,
    )
