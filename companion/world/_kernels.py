"""Numba kernels of the known map: voxel ray traversal and the Euclidean distance transform.

Voxel grid convention (shared with :class:`companion.world.known_map.KnownMap`): ``occ`` is a
C-contiguous uint8 array of shape (nx, ny, nz); voxel (i, j, k) covers
``origin + [i, i+1) * v`` (likewise j, k), and everything outside the grid is occupied.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_BIG = 1.0e12  # "infinite" squared distance in the distance transform (finite, avoids inf - inf)


@njit(cache=True, nogil=True, inline="always")
def _cast(occ, nx, ny, nz, o0, o1, o2, v, px, py, pz, dx, dy, dz, max_range):  # pragma: no cover
    """Distance along a unit direction to the first occupied voxel (Amanatides & Woo, 1987).

    With g = (p - origin) / v the ray's grid coordinates and i = floor(g) the start voxel, each
    axis a keeps the ray parameter of its next voxel boundary and the increment between two::

        tMax_a   = (i_a + 1 - g_a) * v / d_a   (d_a > 0),   (i_a - g_a) * v / d_a   (d_a < 0)
        tDelta_a = v / |d_a|

    Each step crosses the boundary with the smallest tMax, so voxels are visited in the order
    the ray enters them; the entry parameter t of the first occupied voxel is the range.
    Returns 0 when the origin is occupied or outside the grid, ``max_range`` when no voxel
    is entered before it.
    """
    gx = (px - o0) / v
    gy = (py - o1) / v
    gz = (pz - o2) / v
    if not (gx >= 0.0 and gy >= 0.0 and gz >= 0.0 and gx < nx and gy < ny and gz < nz):
        return 0.0
    ix = min(int(gx), nx - 1)
    iy = min(int(gy), ny - 1)
    iz = min(int(gz), nz - 1)
    if occ[ix, iy, iz] != 0:
        return 0.0
    inf = math.inf
    if dx > 0.0:
        sx = 1
        tmx = (ix + 1 - gx) * v / dx
        tdx = v / dx
    elif dx < 0.0:
        sx = -1
        tmx = (ix - gx) * v / dx
        tdx = -v / dx
    else:
        sx = 0
        tmx = inf
        tdx = inf
    if dy > 0.0:
        sy = 1
        tmy = (iy + 1 - gy) * v / dy
        tdy = v / dy
    elif dy < 0.0:
        sy = -1
        tmy = (iy - gy) * v / dy
        tdy = -v / dy
    else:
        sy = 0
        tmy = inf
        tdy = inf
    if dz > 0.0:
        sz = 1
        tmz = (iz + 1 - gz) * v / dz
        tdz = v / dz
    elif dz < 0.0:
        sz = -1
        tmz = (iz - gz) * v / dz
        tdz = -v / dz
    else:
        sz = 0
        tmz = inf
        tdz = inf
    while True:
        if tmx <= tmy and tmx <= tmz:
            t = tmx
            if t >= max_range:
                return max_range
            ix += sx
            if ix < 0 or ix >= nx:
                return t
            tmx += tdx
        elif tmy <= tmz:
            t = tmy
            if t >= max_range:
                return max_range
            iy += sy
            if iy < 0 or iy >= ny:
                return t
            tmy += tdy
        else:
            t = tmz
            if t >= max_range:
                return max_range
            iz += sz
            if iz < 0 or iz >= nz:
                return t
            tmz += tdz
        if occ[ix, iy, iz] != 0:
            return t


@njit(cache=True, nogil=True)
def raycast_one(occ, origin_grid, v, p, d, max_range):  # pragma: no cover
    """Single ray; ``p`` (3,) metres, ``d`` (3,) non-zero direction (normalised here as in
    :func:`raycast_many`, so both give bit-identical ranges). See :func:`_cast`."""
    nx, ny, nz = occ.shape
    inv = 1.0 / math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    return _cast(
        occ, nx, ny, nz, origin_grid[0], origin_grid[1], origin_grid[2], v,
        p[0], p[1], p[2], d[0] * inv, d[1] * inv, d[2] * inv, max_range,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def _cast_row(occ, origin_grid, v, p, d, max_range, out, r):  # pragma: no cover
    """Cast row ``r`` of a batch into ``out[r]`` (direction normalised here)."""
    nx, ny, nz = occ.shape
    dx = d[r, 0]
    dy = d[r, 1]
    dz = d[r, 2]
    inv = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
    out[r] = _cast(
        occ, nx, ny, nz, origin_grid[0], origin_grid[1], origin_grid[2], v,
        p[r, 0], p[r, 1], p[r, 2], dx * inv, dy * inv, dz * inv, max_range,
    )  # fmt: skip


@njit(cache=True, nogil=True, parallel=True)
def raycast_many(occ, origin_grid, v, p, d, max_range, out):  # pragma: no cover
    """Batched rays: ``p`` (N, 3) metres, ``d`` (N, 3) any non-zero length, ``out`` (N,).

    Directions are normalised here. Rays are independent, so the parallel loop is deterministic.
    """
    for r in prange(p.shape[0]):
        _cast_row(occ, origin_grid, v, p, d, max_range, out, r)


@njit(cache=True, nogil=True)
def raycast_many_serial(occ, origin_grid, v, p, d, max_range, out):  # pragma: no cover
    """:func:`raycast_many` on the calling thread: for small batches, where waking the thread pool
    costs more than the rays (and can wait milliseconds for a busy core)."""
    for r in range(p.shape[0]):
        _cast_row(occ, origin_grid, v, p, d, max_range, out, r)


@njit(cache=True, nogil=True)
def _edt_line(f, out, n, loc, bnd):  # pragma: no cover
    """1-D squared Euclidean distance transform (lower envelope of parabolas).

    out[q] = min_p ( (q - p)^2 + f[p] ); the envelope's parabola p_k is valid on
    [bnd[k], bnd[k+1]), where two parabolas p < q intersect at
    s = ((f[q] + q^2) - (f[p] + p^2)) / (2 q - 2 p)  (Felzenszwalb & Huttenlocher, 2012).
    """
    k = 0
    loc[0] = 0
    bnd[0] = -_BIG  # |s| < _BIG / 2 always, so k never drops below 0
    bnd[1] = _BIG
    for q in range(1, n):
        p = loc[k]
        s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        while s <= bnd[k]:
            k -= 1
            p = loc[k]
            s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        k += 1
        loc[k] = q
        bnd[k] = s
        bnd[k + 1] = _BIG
    k = 0
    for q in range(n):
        while bnd[k + 1] < q:
            k += 1
        p = loc[k]
        out[q] = (q - p) * (q - p) + f[p]


@njit(cache=True, parallel=True)
def squared_edt(occ):  # pragma: no cover
    """Squared Euclidean distance (voxel units) from each voxel centre to the nearest occupied one.

    ``occ`` (nx, ny, nz) uint8; returns float32 (nx, ny, nz), 0 on occupied voxels. The 3-D
    transform is three 1-D passes (z, then y, then x): D(x,y,z) = min over x', y', z' of
    (x-x')^2 + (y-y')^2 + (z-z')^2 on occupied voxels, which separates per axis.
    """
    nx, ny, nz = occ.shape
    g = np.empty((nx, ny, nz), dtype=np.float32)
    for i in prange(nx):
        f = np.empty(nz)
        o = np.empty(nz)
        loc = np.empty(nz, dtype=np.int64)
        bnd = np.empty(nz + 1)
        for j in range(ny):
            for k in range(nz):
                f[k] = 0.0 if occ[i, j, k] != 0 else _BIG
            _edt_line(f, o, nz, loc, bnd)
            for k in range(nz):
                g[i, j, k] = o[k]
    for i in prange(nx):
        f = np.empty(ny)
        o = np.empty(ny)
        loc = np.empty(ny, dtype=np.int64)
        bnd = np.empty(ny + 1)
        for k in range(nz):
            for j in range(ny):
                f[j] = g[i, j, k]
            _edt_line(f, o, ny, loc, bnd)
            for j in range(ny):
                g[i, j, k] = o[j]
    for j in prange(ny):
        f = np.empty(nx)
        o = np.empty(nx)
        loc = np.empty(nx, dtype=np.int64)
        bnd = np.empty(nx + 1)
        for k in range(nz):
            for i in range(nx):
                f[i] = g[i, j, k]
            _edt_line(f, o, nx, loc, bnd)
            for i in range(nx):
                g[i, j, k] = o[i]
    return g


@njit(cache=True, nogil=True)
def layer_squared_edt(occ, k, kk, horizontal):  # pragma: no cover
    """Squared distance (voxel units) from each voxel centre of layer ``k`` to the nearest occupied voxel of
    the layers ``|k' - k| <= kk``; everything outside the grid is occupied (a layer beyond it entirely).
    ``horizontal``: the distance in x, y only (``(k' - k)^2`` left out), and the layers beyond the grid (the floor
    below, the ceiling above) free.

    ``occ`` (nx, ny, nz) uint8; returns float64 (nx, ny). The slab's transform separates into each layer's
    2-D transform E_k' (two 1-D passes, y then x) and a minimum over the layers::

        D_k(i, j) = min over |k' - k| <= kk of  (k' - k)^2 + E_k'(i, j)

    so it needs two work arrays of a layer's size, whatever ``kk``. A layer equal to the one before it (walls
    are vertical: most are) reuses its E. Equal to the 3-D transform of the whole grid (:func:`squared_edt`)
    wherever that is at most ``kk^2``.
    """
    nx, ny, nz = occ.shape
    mx, my = nx + 2, ny + 2  # a ring of occupied voxels around the layer
    n = max(mx, my)
    f = np.empty(n)
    o = np.empty(n)
    loc = np.empty(n, dtype=np.int64)
    bnd = np.empty(n + 1)
    g = np.empty((mx, my))  # E_k' of the last layer transformed, with its ring
    out = np.full((nx, ny), _BIG)
    last = -1
    for kp in range(k - kk, k + kk + 1):
        dz2 = 0.0 if horizontal else float((kp - k) * (kp - k))
        if horizontal and (kp < 0 or kp >= nz):
            continue
        if kp < 0 or kp >= nz:  # outside the grid: the whole layer is occupied
            for i in range(nx):
                for j in range(ny):
                    out[i, j] = min(out[i, j], dz2)
            continue
        if last >= 0 and _same_layer(occ, last, kp):
            for i in range(nx):
                for j in range(ny):
                    out[i, j] = min(out[i, j], g[i + 1, j + 1] + dz2)
            continue
        last = kp
        for a in range(mx):
            for b in range(my):
                free = 1 <= a <= nx and 1 <= b <= ny and occ[a - 1, b - 1, kp] == 0
                f[b] = _BIG if free else 0.0
            _edt_line(f, o, my, loc, bnd)
            for b in range(my):
                g[a, b] = o[b]
        for b in range(1, my - 1):
            for a in range(mx):
                f[a] = g[a, b]
            _edt_line(f, o, mx, loc, bnd)
            for a in range(1, mx - 1):
                g[a, b] = o[a]
                out[a - 1, b - 1] = min(out[a - 1, b - 1], o[a] + dz2)
    return out


@njit(cache=True, nogil=True)
def _same_layer(occ, k0, k1):  # pragma: no cover
    """Whether voxel layers ``k0`` and ``k1`` of ``occ`` are occupied alike."""
    nx, ny, _ = occ.shape
    for i in range(nx):
        for j in range(ny):
            if (occ[i, j, k0] != 0) != (occ[i, j, k1] != 0):
                return False
    return True


@njit(cache=True, nogil=True)
def points_occupied(occ, origin_grid, v, p, out):  # pragma: no cover
    """Occupancy of points ``p`` (N, 3) metres into ``out`` (N,) bool; outside the grid (or NaN) counts as
    occupied. Voxel index = floor((p - origin) / v), as :meth:`KnownMap.voxel_index`."""
    nx, ny, nz = occ.shape
    for r in range(p.shape[0]):
        gx = math.floor((p[r, 0] - origin_grid[0]) / v)
        gy = math.floor((p[r, 1] - origin_grid[1]) / v)
        gz = math.floor((p[r, 2] - origin_grid[2]) / v)
        if not (0 <= gx < nx and 0 <= gy < ny and 0 <= gz < nz):  # NaN fails every comparison
            out[r] = True
        else:
            out[r] = occ[int(gx), int(gy), int(gz)] != 0
