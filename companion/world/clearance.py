r"""Clearance of the known map, layer by layer and exact up to a cap: the collision tests of the companion.

:attr:`companion.world.KnownMap.clearance_field_m` is the exact 3-D distance transform of the whole hall
(scenario two: 440 x 340 x 70 voxels, a float32 field of 42 MB and about 100 MB more in temporaries while it
is built). The companion only ever asks whether a point or a segment keeps a radius of a few decimetres, and
mostly at a few altitudes, so this computes, for each voxel layer ``k`` it is asked about, the distance to the
nearest occupied voxel within ``K`` layers of it::

    D_k(i, j) = min over occupied (i', j', k') with |k' - k| <= K of (i - i')^2 + (j - j')^2 + (k - k')^2

    c(i, j) = (sqrt(D_k) - 1/2) v,   exact (equal to the full field) wherever c <= (K - 1/2) v

because an occupied voxel more than ``K`` layers away is more than ``K`` voxels away. Layers below the floor
or above the grid are occupied (as the full field's padding), and so is everything beyond the hall in x, y.
Values above ``cap_m = (K - 1/2) v`` are clipped to it. A layer costs one (nx, ny) float32 array, computed on
first use (:func:`companion.world._kernels.layer_squared_edt`, with one 2-D work array).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from companion.world import _kernels
from companion.world.known_map import KnownMap

__all__ = ["HORIZONTAL_SLAB_M", "LevelClearance", "exact_cap_m"]

#: The altitude band, above and below the UAV, whose obstacles a horizontal move can meet (the harness's frame
#: touches at its altitude and 5 cm above it; two voxels of scenario two), m: the ``slab_m`` of the horizontal
#: clearance the moves under an uncertain horizontal position are tested on.
HORIZONTAL_SLAB_M = 0.1


def exact_cap_m(cap_m: float, voxel_m: float) -> float:
    """The cap a :class:`LevelClearance` asked for ``cap_m`` has: ``(K - 1/2) v`` with ``K = ceil(cap / v + 1/2)``."""
    return (_window(cap_m, voxel_m) - 0.5) * voxel_m


def _window(cap_m: float, voxel_m: float) -> int:
    return max(1, math.ceil(cap_m / voxel_m + 0.5))


class LevelClearance:
    """Clearance of the horizontal voxel layers of a known map, exact up to ``cap_m``, each layer on first use.

    Parameters
    ----------
    known_map : KnownMap
    z_levels_m : sequence of float
        Altitudes whose layers are computed now (others when first asked).
    cap_m : float
        Clearances are exact up to this and clipped to it (rounded up to ``(K - 1/2) v``).
    slab_m : float, optional
        Horizontal clearance instead: the distance in x, y to the nearest occupied voxel within ``slab_m`` above or
        below the layer, the floor and the ceiling left out (the altitude is exact: the down laser). The test of a
        horizontal move under an uncertain horizontal position; the 3-D clearance 0.4 m below a 3 m ceiling was
        never more than 0.4 m, and a move that kept 0.4 m from a pillar counted as keeping the whole margin.

    Attributes
    ----------
    layers : dict of int -> float32 (nx, ny)
        Clearance of each layer computed so far, by voxel layer index ``k = floor(z / v)``, metres, 0 on
        occupied voxels.
    """

    def __init__(self, known_map: KnownMap, z_levels_m: Sequence[float] = (), cap_m: float = 0.8,
                 slab_m: float | None = None) -> None:
        self.map = known_map
        v = known_map.voxel_m
        self.voxel_m = v
        self.horizontal = slab_m is not None
        self._kk = math.ceil(slab_m / v - 1e-9) if slab_m is not None else _window(cap_m, v)
        self.cap_m = exact_cap_m(cap_m, v)
        self.layers: dict[int, np.ndarray] = {}
        for z in z_levels_m:
            self.layer_clearance(self.layer(z))

    def layer_clearance(self, k: int) -> np.ndarray | None:
        """Clearance of voxel layer ``k``, float32 (nx, ny), metres (computed now if it was not); None outside
        the grid."""
        lay = self.layers.get(k)
        if lay is None and 0 <= k < self.map.shape[2]:
            occ = self.map.occupancy
            d2 = _kernels.layer_squared_edt(occ, k, self._kk, self.horizontal).astype(np.float32)  # whole numbers
            c = (np.sqrt(d2) - np.float32(0.5)) * np.float32(self.voxel_m)  # as the full field, in float32
            c[occ[:, :, k] != 0] = 0.0
            lay = self.layers[k] = np.clip(c, 0.0, self.cap_m).astype(np.float32)
        return lay

    def layer(self, z_m: float) -> int:
        """Voxel layer holding altitude ``z_m`` (the rule of :meth:`KnownMap.voxel_index`)."""
        return math.floor((z_m - self.map.origin_m[2]) / self.voxel_m)

    def at(self, points_m: np.ndarray) -> np.ndarray:
        """Clearance of points ``(N, 3)``, metres (0 outside the grid; clipped to ``cap_m``)."""
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        idx, inside = self.map.voxel_index(p)
        out = np.zeros(p.shape[0])
        for k in np.unique(idx[inside, 2]):
            sel = inside & (idx[:, 2] == k)
            out[sel] = self.layer_clearance(int(k))[idx[sel, 0], idx[sel, 1]]
        return out

    def min_in_square(self, points_m: np.ndarray, half_m: float) -> np.ndarray:
        r"""Smallest clearance over every voxel of a point's layer that meets the square around it.

        A pose within ``half_m`` of ``p`` on each horizontal axis (same altitude) lies in one of those voxels,
        so ``min_in_square(p) >= r`` guarantees that :meth:`at` is ``>= r`` at every such pose. With
        ``u = (p - o) / v`` and ``h = half_m / v`` in voxel units, voxel ``a`` (the interval ``[a, a + 1)``)
        of an axis is included when ``floor(u - h) <= a <= max(floor(u - h), ceil(u + h) - 1)`` (the square's
        far edge, where the lattice rounding is a tie, excluded).

        Parameters
        ----------
        points_m : array_like, shape (N, 3)
            Points inside the grid's layers.
        half_m : float
            Half-side of the square, metres (>= 0).

        Returns
        -------
        ndarray of float, shape (N,)
            Metres; 0 where the square leaves the grid.
        """
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        v = self.voxel_m
        u = (p[:, :2] - self.map.origin_m[:2]) / v
        h = half_m / v
        eps = 1e-9
        lo = np.floor(u - h + eps).astype(np.int64)  # voxel of the square's low corner
        hi = np.maximum(lo, np.ceil(u + h - eps).astype(np.int64) - 1)  # the high corner's, its edge excluded
        ks = np.floor((p[:, 2] - self.map.origin_m[2]) / v).astype(np.int64)  # :meth:`layer` of each, at once
        out = np.full(p.shape[0], np.inf)
        nx, ny = self.map.shape[:2]
        span = int((hi - lo).max()) + 1 if p.shape[0] else 0
        for da in range(span):
            a = lo[:, 0] + da
            for db in range(span):
                b = lo[:, 1] + db
                sel = (a <= hi[:, 0]) & (b <= hi[:, 1])
                inside = (a >= 0) & (a < nx) & (b >= 0) & (b < ny)
                c = np.zeros(p.shape[0])
                for k in np.unique(ks[sel & inside]):
                    m = sel & inside & (ks == k)
                    c[m] = self.layer_clearance(int(k))[a[m], b[m]]
                out = np.where(sel, np.minimum(out, c), out)
        return out

    def segment_free(self, a_m: Sequence[float], b_m: Sequence[float], radius_m: float) -> bool:
        """:meth:`KnownMap.segment_free` with ``0 < radius_m <= cap_m``: every sample (each ``v / 2``) clear.

        With a positive radius the samples' clearance test implies the known map's voxel traversal (a
        sample with clearance ``>= radius`` is in a free voxel, and consecutive samples are ``v / 2``
        apart), so only the samples are checked.
        """
        if not 0.0 < radius_m <= self.cap_m:
            raise ValueError(f"radius_m must be in (0, {self.cap_m}], got {radius_m}")
        return self.segment_min(a_m, b_m) >= radius_m

    def segment_min(self, a_m: Sequence[float], b_m: Sequence[float]) -> float:
        """Least clearance along the segment a -> b (each shape (3,)), sampled every ``v / 2``, metres (capped)."""
        a = np.asarray(a_m, dtype=float).reshape(3)
        b = np.asarray(b_m, dtype=float).reshape(3)
        length = float(np.linalg.norm(b - a))
        n = max(2, math.ceil(length / (0.5 * self.voxel_m)) + 1)
        s = np.linspace(0.0, 1.0, n)[:, None]
        return float(self.at(a[None, :] + s * (b - a)[None, :]).min())
