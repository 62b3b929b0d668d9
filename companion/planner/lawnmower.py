"""Boustrophedon (lawnmower) coverage path over the known map at one altitude.

Construction, all deterministic:

1. **Free space.** A point at the flight altitude is usable when its clearance (the known map's
   3-D Euclidean distance field at that altitude, :class:`LevelClearance`) is at least ``clearance_m``.
2. **Lanes.** Straight lines along x (``axis='x'``: constant y) or y, ``lane_spacing_m`` apart,
   centred in the hall's usable band ``[min + clearance, max - clearance]``. Each lane is sampled
   every voxel and clipped to free space: every maximal run of usable samples at least
   ``min_segment_m`` long, shortened by ``grid_m`` at both ends, is one *segment*.
3. **Order.** From the start, repeatedly take the unvisited segment whose nearer end is closest
   by collision-free path length (a multi-goal grid search), enter it there and fly it to its other
   end. Adjacent lanes are nearest, so the result is the back-and-forth boustrophedon, with rooms
   behind walls visited when the sweep reaches them.
4. **Connections.** Consecutive segments are joined by A* (8-connected, octile heuristic) on a
   coarse grid (``grid_m``) of usable cells, the cell path then shortened by line of sight
   (:meth:`LevelClearance.segment_free` with ``radius_m = clearance_m``).

The result is a polyline of world waypoints (N, 2) whose every leg is collision-free with the
clearance (checked with :meth:`LevelClearance.segment_free`; a leg that fails is replaced by its grid
path).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from companion.world import KnownMap, LevelClearance

__all__ = ["LawnmowerPlan", "lawnmower_path", "path_length_m"]

_SQRT2 = math.sqrt(2.0)
_NEIGHBOURS = ((1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
               (1, 1, _SQRT2), (1, -1, _SQRT2), (-1, 1, _SQRT2), (-1, -1, _SQRT2))


class LawnmowerPlan:
    """A coverage path and what it was made of.

    Attributes
    ----------
    waypoints_m : ndarray, shape (N, 2)
        World (x, y) waypoints, metres, the first one the start (when given).
    segments_m : list of ndarray, shape (2, 2)
        The lane segments, in the order flown, each as (entry, exit).
    altitude_m : float
        Flight altitude the free space was taken at, metres.
    """

    def __init__(self, waypoints_m: np.ndarray, segments_m: list[np.ndarray], altitude_m: float) -> None:
        self.waypoints_m = waypoints_m
        self.segments_m = segments_m
        self.altitude_m = altitude_m

    @property
    def length_m(self) -> float:
        """Length of the polyline, metres."""
        return path_length_m(self.waypoints_m)


def path_length_m(waypoints_m: np.ndarray) -> float:
    """Length of a polyline (N, 2) or (N, 3), metres."""
    w = np.asarray(waypoints_m, dtype=float)
    return float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum()) if len(w) > 1 else 0.0


def lawnmower_path(
    known_map: KnownMap,
    altitude_m: float,
    lane_spacing_m: float = 1.2,
    clearance_m: float = 0.5,
    axis: Literal["x", "y"] = "x",
    start_xy_m: Sequence[float] | None = None,
    grid_m: float = 0.1,
    min_segment_m: float = 0.3,
    clearance: LevelClearance | None = None,
) -> LawnmowerPlan:
    """Boustrophedon coverage path over the known map's free space at ``altitude_m``.

    Parameters
    ----------
    known_map : KnownMap
        The map (world ENU, metres).
    altitude_m : float
        Flight altitude, metres above the floor.
    lane_spacing_m : float
        Distance between neighbouring lanes, metres.
    clearance_m : float
        Smallest distance from any obstacle along the whole path, metres.
    axis : {'x', 'y'}
        Direction of the lanes.
    start_xy_m : sequence of float, shape (2,), optional
        Where the path starts (it must be usable); default the first lane's west / south end.
    grid_m : float
        Cell edge of the connection grid, metres.
    min_segment_m : float
        Shorter free runs of a lane are dropped, metres.
    clearance : LevelClearance, optional
        The map's clearance to read (a caller's shared one, of ``known_map`` with ``cap_m >= clearance_m``);
        default one of its own.

    Returns
    -------
    LawnmowerPlan
        ``waypoints_m`` (N, 2) and the lane segments.
    """
    if lane_spacing_m <= 0 or clearance_m < 0 or grid_m <= 0:
        raise ValueError("lane_spacing_m and grid_m must be > 0, clearance_m >= 0")
    if axis not in ("x", "y"):
        raise ValueError(f"axis must be 'x' or 'y', got {axis!r}")
    if clearance is None:
        clearance = LevelClearance(known_map, [altitude_m], cap_m=clearance_m)
    elif clearance.map is not known_map or clearance.cap_m < clearance_m:
        raise ValueError(f"clearance must be of this known map with cap_m >= clearance_m ({clearance_m} m)")
    segments = _lane_segments(clearance, altitude_m, lane_spacing_m, clearance_m, axis, min_segment_m, grid_m)
    if not segments:
        raise ValueError("no free lane segment at this altitude and clearance")
    grid = _Grid(clearance, altitude_m, clearance_m, grid_m)

    pos = segments[0][0].copy() if start_xy_m is None else np.asarray(start_xy_m, dtype=float).reshape(2)
    waypoints: list[np.ndarray] = [pos]
    ordered: list[np.ndarray] = []
    remaining = list(range(len(segments)))
    while remaining:
        goals: dict[tuple[int, int], list[tuple[int, int]]] = {}
        for s in remaining:
            for end in (0, 1):
                goals.setdefault(grid.cell(segments[s][end]), []).append((s, end))
        cells, goal_cell = grid.search(grid.cell(pos), set(goals))
        if goal_cell is None:  # the rest is unreachable from here
            break
        s, end = min(goals[goal_cell])
        seg = segments[s] if end == 0 else segments[s][::-1]
        waypoints.extend(grid.connect(pos, seg[0], cells))
        waypoints.append(seg[1])
        ordered.append(seg.copy())
        pos = seg[1]
        remaining.remove(s)
    wp = _dedupe(np.array(waypoints))
    return LawnmowerPlan(wp, ordered, float(altitude_m))


# ------------------------------------------------------------------------------------------------
# lanes
# ------------------------------------------------------------------------------------------------


def _lane_segments(clearance: LevelClearance, z_m: float, spacing_m: float, clearance_m: float, axis: str,
                   min_segment_m: float, end_trim_m: float) -> list[np.ndarray]:
    """Free runs of every lane, as (2, 2) arrays (start, end), lanes in increasing order.

    Each run is shortened by ``end_trim_m`` at both ends, so that its ends keep some slack for
    the legs that leave the lane towards the connection grid.
    """
    known_map = clearance.map
    lo, hi = known_map.origin_m[:2], known_map.upper_m[:2]
    a = 0 if axis == "x" else 1  # along-lane axis
    b = 1 - a  # across-lane axis
    band_lo, band_hi = lo[b] + clearance_m, hi[b] - clearance_m
    if band_hi < band_lo:
        return []
    n = math.floor((band_hi - band_lo) / spacing_m + 1e-9) + 1
    first = band_lo + 0.5 * ((band_hi - band_lo) - (n - 1) * spacing_m)
    v = known_map.voxel_m
    along = lo[a] + (np.arange(math.ceil((hi[a] - lo[a]) / v - 1e-9)) + 0.5) * v
    out: list[np.ndarray] = []
    for k in range(n):
        c = first + k * spacing_m
        pts = np.empty((along.size, 3))
        pts[:, a] = along
        pts[:, b] = c
        pts[:, 2] = z_m
        ok = clearance.at(pts) >= clearance_m
        for i0, i1 in _runs(ok):
            s0, s1 = along[i0] + end_trim_m, along[i1] - end_trim_m
            if s1 - s0 < min_segment_m:
                continue
            seg = np.empty((2, 2))
            seg[:, a] = (s0, s1)
            seg[:, b] = c
            out.append(seg)
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of every run of True in a 1-D mask."""
    m = np.concatenate([[False], mask.astype(bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _dedupe(wp: np.ndarray, tol_m: float = 1e-6) -> np.ndarray:
    """Drop consecutive duplicates and collinear middle points."""
    keep = [wp[0]]
    for p in wp[1:]:
        if np.linalg.norm(p - keep[-1]) > tol_m:
            keep.append(p)
    out = [keep[0]]
    for i in range(1, len(keep) - 1):
        u, w = keep[i] - out[-1], keep[i + 1] - keep[i]
        if abs(u[0] * w[1] - u[1] * w[0]) < 1e-9 and float(u @ w) > 0:
            continue
        out.append(keep[i])
    if len(keep) > 1:
        out.append(keep[-1])
    return np.array(out)


# ------------------------------------------------------------------------------------------------
# the connection grid
# ------------------------------------------------------------------------------------------------


class _Grid:
    """Coarse 2-D grid of usable cells at one altitude, with grid search and path shortening."""

    def __init__(self, clearance: LevelClearance, z_m: float, clearance_m: float, cell_m: float) -> None:
        known_map = self.map = clearance.map
        self.clearance = clearance
        self.z_m = float(z_m)
        self.clearance_m = float(clearance_m)
        self.cell_m = float(cell_m)
        self.lo = known_map.origin_m[:2].copy()
        ext = known_map.upper_m[:2] - self.lo
        self.nx, self.ny = (math.ceil(e / cell_m - 1e-9) for e in ext)
        xs = self.lo[0] + (np.arange(self.nx) + 0.5) * cell_m
        ys = self.lo[1] + (np.arange(self.ny) + 0.5) * cell_m
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, self.z_m)])
        self.free = (clearance.at(pts) >= clearance_m).reshape(self.nx, self.ny)

    def centre(self, cell: tuple[int, int]) -> np.ndarray:
        return self.lo + (np.array(cell, dtype=float) + 0.5) * self.cell_m

    def cell(self, p: np.ndarray) -> tuple[int, int]:
        """The usable cell nearest to p (its own cell when usable)."""
        i = min(max(int((p[0] - self.lo[0]) // self.cell_m), 0), self.nx - 1)
        j = min(max(int((p[1] - self.lo[1]) // self.cell_m), 0), self.ny - 1)
        if self.free[i, j]:
            return i, j
        for r in range(1, max(self.nx, self.ny)):
            i0, i1, j0, j1 = max(i - r, 0), min(i + r, self.nx - 1), max(j - r, 0), min(j + r, self.ny - 1)
            block = self.free[i0 : i1 + 1, j0 : j1 + 1]
            if block.any():
                ii, jj = np.nonzero(block)
                d = (ii + i0 - i) ** 2 + (jj + j0 - j) ** 2
                k = int(np.argmin(d))  # first minimum: deterministic
                return int(ii[k] + i0), int(jj[k] + j0)
        return i, j

    def search(self, start: tuple[int, int], goals: set[tuple[int, int]]
               ) -> tuple[list[tuple[int, int]], tuple[int, int] | None]:
        """A* from ``start`` to the nearest of ``goals`` (path length), 8-connected, no corner cutting.

        With one goal the octile distance is the (admissible, consistent) heuristic; with several,
        h = 0 (uniform-cost search), so the first goal popped is the nearest by path length.

        Returns
        -------
        cells : list of (i, j)
            The cell path from start to the goal (inclusive); empty when none is reachable.
        goal : (i, j) or None
        """
        if not goals:
            return [], None
        single = next(iter(goals)) if len(goals) == 1 else None

        def h(c: tuple[int, int]) -> float:
            if single is None:
                return 0.0
            dx, dy = abs(c[0] - single[0]), abs(c[1] - single[1])
            return (dx + dy) + (_SQRT2 - 2.0) * min(dx, dy)

        g = {start: 0.0}
        parent: dict[tuple[int, int], tuple[int, int]] = {}
        heap = [(h(start), 0.0, start)]
        closed: set[tuple[int, int]] = set()
        free = self.free
        while heap:
            _, gc, c = heapq.heappop(heap)
            if c in closed:
                continue
            closed.add(c)
            if c in goals:
                path = [c]
                while path[-1] != start:
                    path.append(parent[path[-1]])
                return path[::-1], c
            ci, cj = c
            for di, dj, w in _NEIGHBOURS:
                ni, nj = ci + di, cj + dj
                if not (0 <= ni < self.nx and 0 <= nj < self.ny) or not free[ni, nj]:
                    continue
                if di and dj and not (free[ci + di, cj] and free[ci, cj + dj]):
                    continue
                n = (ni, nj)
                ng = gc + w
                if ng < g.get(n, math.inf) - 1e-12:
                    g[n] = ng
                    parent[n] = c
                    heapq.heappush(heap, (ng + h(n), ng, n))
        return [], None

    def los(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Collision-free straight leg with the clearance."""
        z = self.z_m
        if self.clearance_m <= 0.0:
            return self.map.segment_free((a[0], a[1], z), (b[0], b[1], z))
        return self.clearance.segment_free((a[0], a[1], z), (b[0], b[1], z), self.clearance_m)

    def connect(self, a: np.ndarray, b: np.ndarray, cells: list[tuple[int, int]] | None = None) -> list[np.ndarray]:
        """Waypoints from a (excluded) to b (included) along a collision-free path."""
        if self.los(a, b):
            return [b]
        if cells is None or not cells or cells[-1] != self.cell(b):
            cells, _ = self.search(self.cell(a), {self.cell(b)})
        pts = [a] + [self.centre(c) for c in cells[1:-1]] + [b]
        # shorten by line of sight: from each kept point jump to the farthest visible one
        out = [pts[0]]
        i = 0
        while i < len(pts) - 1:
            j = len(pts) - 1
            while j > i + 1 and not self.los(pts[i], pts[j]):
                j -= 1
            out.append(pts[j])
            i = j
        return out[1:]
