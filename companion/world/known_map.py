"""The known map: 3-D voxel occupancy of a scenario, collision queries and ray casting.

Grid
----
The grid covers the hall, origin ``(x_min_m, y_min_m, 0)``, voxel edge ``v = voxel_m``, shape
(nx, ny, nz) = ceil((hall extent) / v). Voxel (i, j, k) covers
``[x0 + i v, x0 + (i+1) v) x [y0 + j v, ...) x [k v, (k+1) v)``. A voxel is occupied when its
centre lies in an obstacle box (half-open: ``min <= c < max``) or outside the hall; everything
outside the grid (below the floor z < 0, above the grid's top, beyond the outer walls) is
occupied too.

Accuracy
--------
With the centre rule, a box face is moved to the nearest voxel boundary, so the voxel surfaces
lie within v / 2 of the true faces along each axis. When every box face and hall bound is a
multiple of v away from the grid origin (true for the shipped scenarios at v = 0.05 m) the
voxelised obstacles *are* the boxes and :meth:`KnownMap.raycast` matches the analytic slab test
(:meth:`KnownMap.raycast_analytic`) to floating-point precision. Otherwise a ray of direction d
hitting a face with unit normal n is off by up to (v / 2) / |d . n| (larger at grazing
incidence), and a ray passing within v / 2 of an edge may hit in one model and miss in the other;
what always holds is that the voxel hit point lies within sqrt(3) v / 2 of the true solid (every
occupied voxel's centre is inside it). On random rays in an off-lattice test map the median
error is below v / 2 and the 90th percentile below v (``tests/world/test_known_map.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from companion.world import _kernels
from companion.world.scenario import Box, Scenario

__all__ = ["KnownMap", "raycast_boxes_analytic"]


PARALLEL_MIN_RAYS = 1024  # smaller batches run on the calling thread


class KnownMap:
    """Voxel occupancy of a scenario with collision and ray-casting queries.

    Parameters
    ----------
    scenario : Scenario
        The scenario whose boxes are voxelised.
    voxel_m : float, optional
        Voxel edge, metres; default ``scenario.voxel_m`` (0.05 m).

    Attributes
    ----------
    occupancy : ndarray of uint8, shape (nx, ny, nz)
        1 = occupied, indexed [ix, iy, iz].
    origin_m : ndarray, shape (3,)
        World position of the grid corner (x_min_m, y_min_m, 0).
    voxel_m : float
        Voxel edge, metres.
    """

    def __init__(self, scenario: Scenario, voxel_m: float | None = None) -> None:
        v = float(scenario.voxel_m if voxel_m is None else voxel_m)
        if not v > 0:
            raise ValueError(f"voxel_m must be > 0, got {voxel_m!r}")
        hall = scenario.hall
        self.scenario = scenario
        self.hall = hall
        self.voxel_m = v
        self.origin_m = np.array([hall.x_min_m, hall.y_min_m, 0.0])
        self.upper_m = np.array([hall.x_max_m, hall.y_max_m, hall.ceiling_m])
        extent = self.upper_m - self.origin_m
        shape = tuple(math.ceil(e / v - 1e-9) for e in extent)
        self.shape: tuple[int, int, int] = (shape[0], shape[1], shape[2])
        occ = np.zeros(self.shape, dtype=np.uint8)
        # voxels whose centre is beyond the hall (partial voxels at the far sides)
        for axis in range(3):
            centres = self.origin_m[axis] + (np.arange(self.shape[axis]) + 0.5) * v
            outside = centres >= self.upper_m[axis]
            if outside.any():
                sl: list[slice | np.ndarray] = [slice(None)] * 3
                sl[axis] = outside
                occ[tuple(sl)] = 1
        self.boxes: tuple[Box, ...] = tuple(scenario.boxes)
        for box in self.boxes:
            rng = [self._index_range(box.min_m[a], box.max_m[a], a) for a in range(3)]
            if all(r1 > r0 for r0, r1 in rng):
                occ[rng[0][0] : rng[0][1], rng[1][0] : rng[1][1], rng[2][0] : rng[2][1]] = 1
        self.occupancy = np.ascontiguousarray(occ)
        self._clearance: np.ndarray | None = None
        self._column_clearance: dict[int, np.ndarray] = {}  # floor columns' clearance, by the layers they keep free
        self._boxes_min = np.array([b.min_m for b in self.boxes], dtype=float).reshape(-1, 3)
        self._boxes_max = np.array([b.max_m for b in self.boxes], dtype=float).reshape(-1, 3)

    def _index_range(self, lo_m: float, hi_m: float, axis: int) -> tuple[int, int]:
        """Voxel indices [i0, i1) whose centres c_i = o + (i + 1/2) v satisfy lo <= c_i < hi.

        i0 = ceil((lo - o) / v - 1/2), i1 = ceil((hi - o) / v - 1/2); a box thinner than a voxel
        keeps the one voxel holding its centre so that it never vanishes.
        """
        o, v, n = self.origin_m[axis], self.voxel_m, self.shape[axis]
        i0 = math.ceil((lo_m - o) / v - 0.5 - 1e-9)
        i1 = math.ceil((hi_m - o) / v - 0.5 - 1e-9)
        if i1 <= i0 and hi_m > lo_m:
            i0 = math.floor((0.5 * (lo_m + hi_m) - o) / v)
            i1 = i0 + 1
        return max(i0, 0), min(max(i1, 0), n)

    # ----------------------------------------------------------------------------------------
    # indexing and point queries
    # ----------------------------------------------------------------------------------------

    def voxel_index(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Voxel indices of points.

        Parameters
        ----------
        points_m : array_like, shape (N, 3)
            World points, metres.

        Returns
        -------
        idx : ndarray of int64, shape (N, 3)
            floor((p - origin) / v), clipped into the grid.
        inside : ndarray of bool, shape (N,)
            True where the point lies inside the grid.
        """
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        g = np.floor((p - self.origin_m) / self.voxel_m)
        shape = np.array(self.shape)
        inside = np.all((g >= 0) & (g < shape), axis=1) & np.all(np.isfinite(p), axis=1)
        idx = np.clip(np.nan_to_num(g), 0, shape - 1).astype(np.int64)
        return idx, inside

    def is_occupied(self, points_m: np.ndarray) -> np.ndarray:
        """Occupancy of points; outside the grid counts as occupied.

        Parameters
        ----------
        points_m : array_like, shape (N, 3)
            World points, metres.

        Returns
        -------
        ndarray of bool, shape (N,)
        """
        p = _kernel_array(points_m).reshape(-1, 3)
        out = np.empty(p.shape[0], dtype=np.bool_)
        _kernels.points_occupied(self.occupancy, self.origin_m, self.voxel_m, p, out)
        return out

    def point_free(self, x_m: float, y_m: float, z_m: float) -> bool:
        """True when the voxel holding (x, y, z) is free."""
        return not bool(self.is_occupied(np.array([[x_m, y_m, z_m]]))[0])

    def occupancy_slice(self, z_m: float) -> np.ndarray:
        """Horizontal occupancy slice at height z.

        Returns
        -------
        ndarray of bool, shape (nx, ny)
            Occupied voxels of the layer holding z (all True when z is outside the grid).
        """
        k = math.floor(z_m / self.voxel_m)
        if not 0 <= k < self.shape[2]:
            return np.ones(self.shape[:2], dtype=bool)
        return self.occupancy[:, :, k] != 0

    # ----------------------------------------------------------------------------------------
    # clearance (Euclidean distance transform)
    # ----------------------------------------------------------------------------------------

    @property
    def clearance_field_m(self) -> np.ndarray:
        """Clearance of every voxel, metres, computed on first use.

        c = (sqrt(D) - 1/2) v on free voxels, with D the squared distance (voxel units) from the
        voxel's centre to the nearest occupied voxel's centre (exact 3-D EDT, everything outside
        the grid occupied); 0 on occupied voxels. For the nearest obstacle along an axis, c is
        the distance from the voxel centre to the obstacle face; in general the true clearance of
        a point in the voxel is within about one voxel of c.

        Returns
        -------
        ndarray of float32, shape (nx, ny, nz)
        """
        if self._clearance is None:
            padded = np.ones(tuple(n + 2 for n in self.shape), dtype=np.uint8)
            padded[1:-1, 1:-1, 1:-1] = self.occupancy
            d2 = _kernels.squared_edt(padded)[1:-1, 1:-1, 1:-1]
            c = (np.sqrt(d2) - np.float32(0.5)) * np.float32(self.voxel_m)
            c[self.occupancy != 0] = 0.0
            self._clearance = np.ascontiguousarray(np.maximum(c, 0.0), dtype=np.float32)
        return self._clearance

    def clearance_at(self, points_m: np.ndarray) -> np.ndarray:
        """Clearance of points (see :attr:`clearance_field_m`), 0 outside the grid.

        Parameters
        ----------
        points_m : array_like, shape (N, 3)

        Returns
        -------
        ndarray of float, shape (N,)
        """
        idx, inside = self.voxel_index(points_m)
        c = self.clearance_field_m[idx[:, 0], idx[:, 1], idx[:, 2]].astype(float)
        return np.where(inside, c, 0.0)

    def clearance_m(self, x_m: float, y_m: float, z_m: float) -> float:
        """Clearance of one point, metres (see :attr:`clearance_field_m`)."""
        return float(self.clearance_at(np.array([[x_m, y_m, z_m]]))[0])

    def landing_spots(self, x_m: float, y_m: float, top_m: float, margin_m: float) -> np.ndarray:
        r"""The floor columns where a UAV can descend from ``top_m`` to the floor with ``margin_m`` spare, nearest
        to (x, y) first.

        A floor column is blocked when any voxel of it below ``top_m`` is occupied; its clearance is the
        2-D distance transform of the blocked columns (walls beyond the hall count as blocked),
        :math:`c = (\sqrt{D} - 1/2) v`; a column qualifies when :math:`c \ge` ``margin_m``.

        Parameters
        ----------
        x_m, y_m : float
            Where the UAV is (world), m.
        top_m : float
            Height it descends from, m.
        margin_m : float
            Horizontal distance to keep from anything in the way, m.

        Returns
        -------
        numpy.ndarray, shape (n, 2)
            World x, y of the qualifying columns' centres, m, by distance from (x, y); (x, y) itself first when
            its own column qualifies. Empty when none does.
        """
        v = self.voxel_m
        ok = self._floor_column_clearance(max(1, min(self.shape[2], math.ceil(top_m / v)))) >= margin_m
        (idx, inside) = self.voxel_index(np.array([[x_m, y_m, 0.0]]))
        ii, jj = np.nonzero(ok)
        spots = np.column_stack([self.origin_m[0] + (ii + 0.5) * v, self.origin_m[1] + (jj + 0.5) * v])
        spots = spots[np.argsort((spots[:, 0] - x_m) ** 2 + (spots[:, 1] - y_m) ** 2, kind="stable")]
        if inside[0] and ok[idx[0, 0], idx[0, 1]]:
            spots = np.vstack([[x_m, y_m], spots])
        return spots

    def _floor_column_clearance(self, k: int) -> np.ndarray:
        """Each floor column's clearance from the columns blocked in their lowest ``k`` layers, m, shape (nx, ny)
        (:meth:`landing_spots`; computed once per ``k``: the map never changes, and a landing asks a few times)."""
        clear = self._column_clearance.get(k)
        if clear is None:
            padded = np.ones((self.shape[0] + 2, self.shape[1] + 2, 1), dtype=np.uint8)
            padded[1:-1, 1:-1, 0] = (self.occupancy[:, :, :k] != 0).any(axis=2)
            clear = (np.sqrt(_kernels.squared_edt(padded)[1:-1, 1:-1, 0]) - 0.5) * self.voxel_m
            self._column_clearance[k] = clear
        return clear

    # ----------------------------------------------------------------------------------------
    # segments and rays
    # ----------------------------------------------------------------------------------------

    def segment_free(self, a_m: Sequence[float], b_m: Sequence[float], radius_m: float = 0.0) -> bool:
        """Whether the straight segment a -> b is collision-free.

        With ``radius_m = 0`` the exact voxel traversal is used: free when both end voxels are
        free and the ray from a towards b meets no occupied voxel before |b - a|. With
        ``radius_m > 0`` the segment is sampled every v / 2 and every sample's clearance must be
        >= radius (a sphere of that radius swept along the segment, to within about a voxel).

        Parameters
        ----------
        a_m, b_m : array_like, shape (3,)
            End points, metres.
        radius_m : float
            Inflation radius, metres (>= 0).

        Returns
        -------
        bool
        """
        a = _kernel_array(a_m).reshape(3)
        b = _kernel_array(b_m).reshape(3)
        if radius_m < 0:
            raise ValueError(f"radius_m must be >= 0, got {radius_m}")
        if self.is_occupied(np.stack([a, b])).any():
            return False
        length = float(np.linalg.norm(b - a))
        if length > 0.0:
            hit = _kernels.raycast_one(self.occupancy, self.origin_m, self.voxel_m, a, b - a, length)
            if hit < length:
                return False
        if radius_m > 0.0:
            n = max(2, math.ceil(length / (0.5 * self.voxel_m)) + 1)
            s = np.linspace(0.0, 1.0, n)[:, None]
            samples = a[None, :] + s * (b - a)[None, :]
            if np.any(self.clearance_at(samples) < radius_m):
                return False
        return True

    def raycast(self, origin_m: Sequence[float], direction: Sequence[float], max_range_m: float) -> float:
        """Range along a ray to the first occupied voxel (3-D DDA, Amanatides & Woo).

        Parameters
        ----------
        origin_m : array_like, shape (3,)
            Ray origin, metres.
        direction : array_like, shape (3,)
            Ray direction, any non-zero length (normalised here).
        max_range_m : float
            Maximum range, metres.

        Returns
        -------
        float
            Distance to the entry of the first occupied voxel, metres; 0 when the origin is
            occupied or outside the grid; ``max_range_m`` when nothing is hit within it.
        """
        o = _kernel_array(origin_m).reshape(3)
        d = _kernel_array(direction).reshape(3)
        norm = math.sqrt(float(d @ d))
        if not norm > 0.0 or not math.isfinite(norm):
            raise ValueError(f"direction must be non-zero and finite, got {d.tolist()}")
        return float(_kernels.raycast_one(self.occupancy, self.origin_m, self.voxel_m, o, d, float(max_range_m)))

    def raycast_batch(self, origins_m: np.ndarray, directions: np.ndarray, max_range_m: float) -> np.ndarray:
        """Batched :meth:`raycast` (numba, parallel over rays, deterministic).

        Parameters
        ----------
        origins_m : array_like, shape (N, 3)
            Ray origins, metres.
        directions : array_like, shape (N, 3)
            Ray directions, any non-zero length.
        max_range_m : float
            Maximum range, metres.

        Returns
        -------
        ndarray of float, shape (N,)
            Ranges, metres.
        """
        o = _kernel_array(origins_m).reshape(-1, 3)
        d = _kernel_array(directions).reshape(-1, 3)
        if o.shape != d.shape:
            raise ValueError(f"origins {o.shape} and directions {d.shape} differ in shape")
        norms = np.einsum("ij,ij->i", d, d)
        if not np.all(norms > 0.0) or not np.all(np.isfinite(norms)):
            raise ValueError("every direction must be non-zero and finite")
        out = np.empty(o.shape[0], dtype=np.float64)
        kernel = _kernels.raycast_many if len(o) >= PARALLEL_MIN_RAYS else _kernels.raycast_many_serial
        kernel(self.occupancy, self.origin_m, self.voxel_m, o, d, float(max_range_m), out)
        return out

    def warm_up(self) -> None:
        """Compile the kernels of the point and ray queries, or load them from numba's cache, with one query each.

        numba compiles a kernel on its first call (seconds each with an empty cache); a process that keeps a clock
        calls this before it starts, so that no query of its mission compiles: :meth:`is_occupied` (and
        :meth:`segment_free`), :meth:`raycast`, :meth:`raycast_batch` on the calling thread and in parallel, and
        :meth:`landing_spot`'s distance transform.
        """
        centre = self.origin_m + 0.5 * self.voxel_m * np.asarray(self.shape, dtype=float)
        ahead = np.array([1.0, 0.0, 0.0])
        self.is_occupied(centre[None, :])
        self.raycast(centre, ahead, 1.0)
        for n_rays in (1, PARALLEL_MIN_RAYS):
            self.raycast_batch(np.tile(centre, (n_rays, 1)), np.tile(ahead, (n_rays, 1)), 1.0)
        self.landing_spots(float(centre[0]), float(centre[1]), 1.0, self.voxel_m)

    def raycast_analytic(
        self, origins_m: np.ndarray, directions: np.ndarray, max_range_m: float
    ) -> np.ndarray:
        """Exact ranges against the scenario's boxes and the hall's bounds (numpy slab test).

        For cross-checking :meth:`raycast_batch`; see :func:`raycast_boxes_analytic`.

        Parameters
        ----------
        origins_m, directions : array_like, shape (N, 3)
        max_range_m : float

        Returns
        -------
        ndarray of float, shape (N,)
        """
        return raycast_boxes_analytic(
            origins_m, directions, max_range_m, self._boxes_min, self._boxes_max, self.origin_m, self.upper_m
        )


def _kernel_array(values: npt.ArrayLike) -> np.ndarray:
    """``values`` as a C-contiguous, writable float64 array (copied when it is not), as every kernel takes them.

    numba types a read-only array apart from a writable one, so a read-only view (``np.broadcast_to`` of one row
    is C-contiguous) would compile a kernel of its own on its first use, in flight.
    """
    return np.require(values, dtype=np.float64, requirements=("C", "W"))


def raycast_boxes_analytic(
    origins_m: np.ndarray,
    directions: np.ndarray,
    max_range_m: float,
    boxes_min_m: np.ndarray,
    boxes_max_m: np.ndarray,
    bounds_min_m: np.ndarray,
    bounds_max_m: np.ndarray,
    chunk: int = 4096,
) -> np.ndarray:
    """Exact ray ranges inside a bounded region with solid boxes (slab test).

    For a ray p + t d and a box [lo, hi], per axis t1 = (lo - p) / d, t2 = (hi - p) / d; the
    ray is inside the box for t in [t_in, t_out] with

        t_in = max_a min(t1_a, t2_a),   t_out = min_a max(t1_a, t2_a),

    and hits it when t_in <= t_out and t_out >= 0, at range max(t_in, 0). The region's bound is
    hit at its exit t_out; a ray starting outside the region has range 0.

    Parameters
    ----------
    origins_m, directions : array_like, shape (N, 3)
        Ray origins (metres) and non-zero directions (normalised here).
    max_range_m : float
        Maximum range, metres.
    boxes_min_m, boxes_max_m : array_like, shape (M, 3)
        Box corners, metres.
    bounds_min_m, bounds_max_m : array_like, shape (3,)
        The free region's bounds (the hall), metres.
    chunk : int
        Rays per vectorised block (memory ~ chunk * M * 3 floats).

    Returns
    -------
    ndarray of float, shape (N,)
        Ranges, metres, <= ``max_range_m``.
    """
    p_all = np.asarray(origins_m, dtype=float).reshape(-1, 3)
    d_all = np.asarray(directions, dtype=float).reshape(-1, 3)
    d_all = d_all / np.linalg.norm(d_all, axis=1, keepdims=True)
    lo_b = np.asarray(boxes_min_m, dtype=float).reshape(-1, 3)
    hi_b = np.asarray(boxes_max_m, dtype=float).reshape(-1, 3)
    lo_h = np.asarray(bounds_min_m, dtype=float).reshape(3)
    hi_h = np.asarray(bounds_max_m, dtype=float).reshape(3)
    out = np.empty(p_all.shape[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        for s in range(0, p_all.shape[0], chunk):
            p = p_all[s : s + chunk]
            d = d_all[s : s + chunk]
            inv = 1.0 / np.where(d == 0.0, 1e-300, d)  # zero component -> +-huge slopes, never NaN
            # hall exit
            t1 = (lo_h - p) * inv
            t2 = (hi_h - p) * inv
            t_exit = np.min(np.maximum(t1, t2), axis=1)
            inside = np.all((p >= lo_h) & (p < hi_h), axis=1)
            best = np.where(inside, np.minimum(t_exit, max_range_m), 0.0)
            if lo_b.shape[0]:
                t1 = (lo_b[None, :, :] - p[:, None, :]) * inv[:, None, :]
                t2 = (hi_b[None, :, :] - p[:, None, :]) * inv[:, None, :]
                t_in = np.max(np.minimum(t1, t2), axis=2)
                t_out = np.min(np.maximum(t1, t2), axis=2)
                hit = (t_in <= t_out) & (t_out >= 0.0)
                t_hit = np.where(hit, np.maximum(t_in, 0.0), np.inf)
                best = np.minimum(best, np.min(t_hit, axis=1))
            out[s : s + chunk] = best
    return out
