"""The compiled (numba) functions of the search model: the state's bit fields, the step (the paper's
transition, observation and reward), the heuristic, the legal actions and the value field's Dijkstra.

They read the model's data only through the arrays :class:`~companion.planner.search.model.SearchModel` builds
(``ints`` and ``fl`` in the layouts below, the clearance, zone, explored and target arrays), so the solver can
call them without Python; the model module documents the state, the actions and the rewards they implement.
"""

from __future__ import annotations

import heapq
import math

import numba
import numpy as np

__all__ = ["FORWARD", "GO_DOWN", "GO_UP", "HOVER", "N_ACTIONS", "TURN_LEFT", "TURN_RIGHT", "YAW_BITS", "Z_BITS",
           "jit_heuristic", "jit_legal", "jit_step"]

FORWARD, TURN_LEFT, TURN_RIGHT, HOVER, GO_UP, GO_DOWN = 0, 1, 2, 3, 4, 5
N_ACTIONS = 6
YAW_BITS = 7
Z_BITS = 3
_RANGE_BIN_M = 0.25
_RANGE_BINS = 4

# ints layout
(_BX, _BY, _BT, _SH_Y, _SH_YAW, _SH_Z, _SH_T, _SH_DONE, _SH_SEEN, _NX, _NY, _NYAW, _NZ, _NCOLS, _NROWS,
 _ALIAS_A, _ALIAS_B, _NT, _HX, _HY, _HF) = range(21)
# fl layout
(_X0, _Y0, _Q, _GX0, _GY0, _CELL, _VX, _VPSI, _VZ, _SXY, _SPSI, _TANH, _TANV, _PD0, _ZGOOD, _ZMIN, _DYAW,
 _R_DET, _R_NEW, _R_HIT, _R_OUT, _GAMMA, _RHIT, _KSTEP, _RFWD, _LFWD, _RHOLD) = range(27)



@numba.njit(cache=True)
def _fields(ints, s):
    ix = s & ((1 << ints[_BX]) - 1)
    iy = (s >> ints[_SH_Y]) & ((1 << ints[_BY]) - 1)
    iyaw = (s >> ints[_SH_YAW]) & ((1 << YAW_BITS) - 1)
    iz = (s >> ints[_SH_Z]) & ((1 << Z_BITS) - 1)
    it = (s >> ints[_SH_T]) & ((1 << ints[_BT]) - 1)
    done = (s >> ints[_SH_DONE]) & 1
    seen = s >> ints[_SH_SEEN]
    return ix, iy, iyaw, iz, it, done, seen


@numba.njit(cache=True)
def _pack(ints, ix, iy, iyaw, iz, it, done, seen):
    return np.int64(ix | (iy << ints[_SH_Y]) | (iyaw << ints[_SH_YAW]) | (iz << ints[_SH_Z])
                    | (it << ints[_SH_T]) | (done << ints[_SH_DONE]) | (seen << ints[_SH_SEEN]))


@numba.njit(cache=True)
def _in_view(fl, x, y, z, c, s, px, py):
    """Footprint test: ``(f, l) = R(-psi)(p - (x, y))``, ``|f| <= z tan(vfov/2)``, ``|l| <= z tan(hfov/2)``."""
    dx = px - x
    dy = py - y
    f = c * dx + s * dy
    lat = -s * dx + c * dy
    return abs(f) <= z * fl[_TANV] and abs(lat) <= z * fl[_TANH]


@numba.njit(cache=True)
def _p_detect(fl, z):
    """``p_d(z) = p_0`` up to ``z_good``, then falling linearly to 0 at ``2 z_good``."""
    if z <= fl[_ZGOOD]:
        return fl[_PD0]
    return fl[_PD0] * max(0.0, 1.0 - (z - fl[_ZGOOD]) / fl[_ZGOOD])


@numba.njit(cache=True)
def _first_hit(r_cm, clear, ix, iy, iz, jx, jy, iz2):
    """First lattice point ``k`` of the move ``(ix, iy, iz) -> (jx, jy, iz2)`` that is a hit, -1 if none.

    The points ``p_k`` are sampled every lattice step at the new altitude; ``p_k`` is a hit when
    ``c(p_k) < min(r, c(p_0))``, ``r`` = ``r_cm`` (``r_hit`` for a hit, module docstring).
    """
    lim = min(r_cm, float(clear[ix, iy, iz]))
    n = max(abs(jx - ix), abs(jy - iy))
    for k in range(n + 1):
        kx = ix + round((jx - ix) * k / max(n, 1))
        ky = iy + round((jy - iy) * k / max(n, 1))
        if clear[kx, ky, iz2] < lim:
            return k
    return -1


@numba.njit(cache=True)
def _ranges(ints, fl, clear, ix, iy, iz, psi):
    """Binned ranges of the four horizontal rangers (front, left, back, right) at a lattice pose.

    Each ray is marched by the clearance (sphere tracing: ``t <- t + c(p + t u)``, at least one lattice
    step) until the clearance falls below one lattice step (the obstacle) or ``t`` reaches ``R``; its bin is
    ``min(N_R - 1, floor(t / dR))`` (``_RANGE_BIN_M``, ``_RANGE_BINS``), 2 bits per ranger.
    """
    q = fl[_Q]
    r_max = _RANGE_BIN_M * (_RANGE_BINS - 1)
    code = 0
    for k in range(4):
        ang = psi + 0.5 * math.pi * k
        ux = math.cos(ang)
        uy = math.sin(ang)
        t = 0.0
        while t < r_max:
            kx = ix + round(t * ux / q)
            ky = iy + round(t * uy / q)
            if kx < 0 or ky < 0 or kx >= ints[_NX] or ky >= ints[_NY]:
                break
            c = 0.01 * clear[kx, ky, iz]
            if c < q:
                break
            t += c
        code |= min(_RANGE_BINS - 1, int(t / _RANGE_BIN_M)) << (2 * k)
    return code


@numba.njit(cache=True)
def jit_step(data, s, a):
    """Generative step ``(s, a) -> (s', o, r, terminal)`` of the search model (module docstring)."""
    ints, fl, cost, clear, zone, explored, searchable, target_cells, alias, _hfield, _hdir = data
    ix, iy, iyaw, iz, it, done, seen = _fields(ints, s)
    if done == 1:
        return np.int64(s), np.int64(0), 0.0, True
    q = fl[_Q]
    nyaw = ints[_NYAW]
    r = cost[a]
    obs = 0
    # --- transition, Eq. (3)-(4): P(t+1) = P(t) + T_r (V_m dt + P_w)
    psi = iyaw * fl[_DYAW]
    psi_w = np.random.normal(0.0, fl[_SPSI])
    x_w = np.random.normal(0.0, fl[_SXY])
    y_w = np.random.normal(0.0, fl[_SXY])
    fwd = fl[_VX] if a == FORWARD else 0.0
    dpsi = 0.0
    if a == TURN_LEFT:
        dpsi = fl[_VPSI]
    elif a == TURN_RIGHT:
        dpsi = -fl[_VPSI]
    c = math.cos(psi + psi_w)
    sn = math.sin(psi + psi_w)
    bx = fwd + x_w
    x = fl[_X0] + ix * q
    y = fl[_Y0] + iy * q
    x2 = x + c * bx - sn * y_w
    y2 = y + sn * bx + c * y_w
    iyaw2 = round((psi + dpsi + psi_w) / fl[_DYAW]) % nyaw
    iz2 = iz
    if a == GO_UP:
        iz2 = iz + 1
    elif a == GO_DOWN:
        iz2 = iz - 1
    if iz2 < 0 or iz2 >= ints[_NZ]:  # altitude band: refused, out of flying zone
        return np.int64(s), np.int64(4), r + fl[_R_OUT], False
    jx = round((x2 - fl[_X0]) / q)
    jy = round((y2 - fl[_Y0]) / q)
    if jx < 0 or jy < 0 or jx >= ints[_NX] or jy >= ints[_NY] or zone[jx, jy] == 0:
        return np.int64(s), np.int64(4), r + fl[_R_OUT], False
    # collision: every lattice point along the move at the new altitude, O(1) lookups (module docstring)
    k = _first_hit(fl[_RHIT], clear, ix, iy, iz, jx, jy, iz2)
    if k >= 0:
        n = max(abs(jx - ix), abs(jy - iy), 1)
        s2 = _pack(ints, ix + round((jx - ix) * k / n), iy + round((jy - iy) * k / n), iyaw2, iz2, it, 1, seen)
        return s2, np.int64(2), r + fl[_R_HIT], True
    # --- observation: explored cells and detection in the footprint at the new pose
    z = fl[_ZMIN] + iz2 * fl[_VZ]
    xq = fl[_X0] + jx * q
    yq = fl[_Y0] + jy * q
    psi2 = iyaw2 * fl[_DYAW]
    c2 = math.cos(psi2)
    s2n = math.sin(psi2)
    reach = z * math.sqrt(fl[_TANH] * fl[_TANH] + fl[_TANV] * fl[_TANV])
    cell = fl[_CELL]
    c0 = max(0, math.floor((xq - reach - fl[_GX0]) / cell))
    c1 = min(ints[_NCOLS] - 1, math.floor((xq + reach - fl[_GX0]) / cell))
    r0 = max(0, math.floor((yq - reach - fl[_GY0]) / cell))
    r1 = min(ints[_NROWS] - 1, math.floor((yq + reach - fl[_GY0]) / cell))
    first = -1
    ncols = ints[_NCOLS]
    for row in range(r0, r1 + 1):
        for col in range(c0, c1 + 1):
            cid = row * ncols + col
            if searchable[cid] == 0 or explored[cid] != 0:
                continue
            bit = alias[cid]
            if (seen >> bit) & 1:
                continue
            cx = fl[_GX0] + (col + 0.5) * cell
            cy = fl[_GY0] + (row + 0.5) * cell
            if _in_view(fl, xq, yq, z, c2, s2n, cx, cy):
                seen |= np.int64(1) << bit
                r += fl[_R_NEW]
                if first < 0:
                    first = cid
    obs = _ranges(ints, fl, clear, jx, jy, iz2, psi2) << 3 | (first + 1) << 11
    tc = target_cells[it]
    tr = tc // ncols
    tcol = tc - tr * ncols
    tx = fl[_GX0] + (tcol + 0.5) * cell
    ty = fl[_GY0] + (tr + 0.5) * cell
    if _in_view(fl, xq, yq, z, c2, s2n, tx, ty) and np.random.random() < _p_detect(fl, z):
        s2 = _pack(ints, jx, jy, iyaw2, iz2, it, 1, seen)
        return s2, np.int64(obs | 1), r + fl[_R_DET], True
    return _pack(ints, jx, jy, iyaw2, iz2, it, 0, seen), np.int64(obs), r, False


@numba.njit(cache=True)
def jit_heuristic(data, s):
    """``h(s) = K + gamma^n_turn(s) H(x, y, z)``: the path value, discounted by the turns to face the path.

    ``K = c_F / (1 - gamma)`` (the step costs of the path and the continuation, module docstring),
    ``n_turn = max(0, |wrap(psi - psi*)| - pi / 8) / (v_psi t_f)`` with ``psi*`` the direction of the
    field's steepest ascent (:meth:`SearchModel.refresh`); 0 when terminal.
    """
    ints = data[0]
    fl = data[1]
    hfield = data[9]
    hdir = data[10]
    ix, iy, iyaw, iz, _it, done, _seen = _fields(ints, s)
    if done == 1:
        return 0.0
    f = ints[_HF]
    i = min(ix // f, ints[_HX] - 1)
    j = min(iy // f, ints[_HY] - 1)
    h = hfield[i, j, iz]
    d = hdir[i, j, iz]
    if np.isnan(d):  # a source of the field (or unreachable): no heading to face
        return fl[_KSTEP] + h
    dpsi = abs((iyaw * fl[_DYAW] - d + math.pi) % (2.0 * math.pi) - math.pi)
    n_turn = max(0.0, dpsi - math.pi / 8.0) / fl[_VPSI]
    return fl[_KSTEP] + h * fl[_GAMMA] ** n_turn


@numba.njit(cache=True)
def jit_legal(data, s, out):
    """Legal mask: the search actions whose noise-free move is not a hit and stays in the altitude band and zone.

    The nominal move of Go-up and Go-down (``+-v_z t_f``, tested at the new altitude as :func:`jit_step` does) is
    checked with :func:`_first_hit`; Forward's along the heading, ``l_F`` long with the clearance ``r_F`` (the
    policy's root rule, :meth:`SearchModel.set_forward_margin`; by default ``v_x t_f`` and ``r_hit``); the turns
    and Hover have no nominal translation. Where the clearance is below ``r_H`` (the policy's hold rule,
    :meth:`SearchModel.set_hold_margin`; 0 by default) the turns, Go-up and Go-down are illegal, and Hover is legal
    only when Forward is not (so that a node keeps an action; the root then escapes instead). The belief node takes
    its mask from the state that created it (the real pose at the root), so this prunes the search, as TAPIR's
    RockSample prunes by its legal actions; the other particles of a node still pay the hit penalty of
    :func:`jit_step` when their noisy move hits.
    """
    ints, fl, _cost, clear, zone = data[0], data[1], data[2], data[3], data[4]
    ix, iy, iyaw, iz, _it, done, _seen = _fields(ints, s)
    out[:] = done == 0
    if done == 1:
        return
    out[GO_UP] = iz < ints[_NZ] - 1 and _first_hit(fl[_RHIT], clear, ix, iy, iz, ix, iy, iz + 1) < 0
    out[GO_DOWN] = iz > 0 and _first_hit(fl[_RHIT], clear, ix, iy, iz, ix, iy, iz - 1) < 0
    psi = iyaw * fl[_DYAW]
    q = fl[_Q]
    jx = ix + round(fl[_VX] * math.cos(psi) / q)
    jy = iy + round(fl[_VX] * math.sin(psi) / q)
    inside = 0 <= jx < ints[_NX] and 0 <= jy < ints[_NY]
    lx = min(max(ix + round(fl[_LFWD] * math.cos(psi) / q), 0), ints[_NX] - 1)  # the checked length's end
    ly = min(max(iy + round(fl[_LFWD] * math.sin(psi) / q), 0), ints[_NY] - 1)
    out[FORWARD] = inside and zone[jx, jy] != 0 and _first_hit(fl[_RFWD], clear, ix, iy, iz, lx, ly, iz) < 0
    if clear[ix, iy, iz] < fl[_RHOLD]:
        out[TURN_LEFT] = out[TURN_RIGHT] = out[GO_UP] = out[GO_DOWN] = False
        out[HOVER] = not out[FORWARD]


@numba.njit(cache=True)
def _dijkstra_value(free, src_cost, step_cost, level_cost):
    """Max-product value field by Dijkstra in -log space on the altitude levels' 8-connected lattices.

    ``cost(p) = min_u src_cost(u) + sum over the path's moves of len(move) step_cost(p') + m(p, u) level_cost``
    with ``len`` 1 or sqrt 2 lattice steps, ``step_cost(p')`` the cost per lattice step of entering ``p'``
    and ``m`` the number of level changes (Go-up / Go-down between free points of one column); returns
    ``exp(-cost)`` (0 where unreachable). ``free``, ``src_cost`` and ``step_cost`` are ``(nx, ny, nz)``.
    """
    nx, ny, nz = free.shape
    cost = np.full((nx, ny, nz), np.inf)
    heap = [(0.0, 0, 0, 0)]
    heap.pop()
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if np.isfinite(src_cost[i, j, k]):
                    cost[i, j, k] = src_cost[i, j, k]
                    heap.append((src_cost[i, j, k], i, j, k))
    heapq.heapify(heap)
    d2 = math.sqrt(2.0)
    while len(heap) > 0:
        cst, i, j, k = heapq.heappop(heap)
        if cst > cost[i, j, k]:
            continue
        for di in range(-1, 2):
            for dj in range(-1, 2):
                if di == 0 and dj == 0:
                    continue
                a = i + di
                b = j + dj
                if a < 0 or b < 0 or a >= nx or b >= ny or not free[a, b, k]:
                    continue
                nc = cst + step_cost[a, b, k] * (d2 if di != 0 and dj != 0 else 1.0)
                if nc < cost[a, b, k]:
                    cost[a, b, k] = nc
                    heapq.heappush(heap, (nc, a, b, k))
        for dk in (-1, 1):
            c = k + dk
            if 0 <= c < nz and free[i, j, c]:
                nc = cst + level_cost
                if nc < cost[i, j, c]:
                    cost[i, j, c] = nc
                    heapq.heappush(heap, (nc, i, j, c))
    return np.exp(-cost)


def _ascent_direction(v: np.ndarray) -> np.ndarray:
    """Direction of steepest ascent of a value field on its 8-connected lattice.

    Parameters
    ----------
    v : float64 (hx, hy)
        Field, first index along x.

    Returns
    -------
    float64 (hx, hy)
        ``psi* = atan2(dj, di)`` of the best neighbour ``(i + di, j + dj)`` when it beats ``v[i, j]``, NaN
        at local maxima (the field's sources) and where the field is 0.
    """
    hx, hy = v.shape
    pad = np.pad(v, 1, constant_values=0.0)
    best = v.copy()
    out = np.full(v.shape, np.nan)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == 0 and dj == 0:
                continue
            nb = pad[1 + di : 1 + di + hx, 1 + dj : 1 + dj + hy]
            better = nb > best
            best = np.where(better, nb, best)
            out = np.where(better, math.atan2(dj, di), out)
    return out



@numba.njit(cache=True)
def _seed_numba(seed):
    """Seed numba's generator (the one the compiled step draws from); for tests and tools."""
    np.random.seed(seed)
