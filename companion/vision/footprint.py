"""The camera footprint on the floor as explored cells: only what the camera really saw.

Rule
----
Rays are cast from the camera centre C through a grid of ``n_u x n_v`` pixel samples (block
centres ``u_i = (i + 1/2) W / n_u - 1/2``, likewise v) into the known map
(:meth:`KnownMap.raycast_batch`). A sample *reaches the floor* when its first hit is at floor level
(hit height ``C_z + r d_z <= voxel / 2``, d unit); a ray ending on a wall, a pillar or a box top
does not. Each sample belongs to the cell of its ray's intersection with the floor plane
(ray-plane: ``P = C + (-C_z / d_z) d``), visible or not. A cell is explored when

1. its centre is in the image (projects inside the frame, in front of the camera) and the ray from
   C to the centre reaches the floor there (same test), and
2. at least ``min_visible_fraction`` (default 50 %) of the cell's in-image samples reach the floor.

Rule 1 is necessary for more than half of the cell to be in view (a convex footprint that misses
the centre of a square lies in a half-plane that misses it, and covers at most half of the square);
rule 2 rejects cells mostly hidden behind or under obstacles. Non-searchable cells (mostly under
obstacles) are left out unless asked for.
"""

from __future__ import annotations

import numpy as np

from companion.vision.geometry import CameraIntrinsics, Pose, camera_rotation, pixel_rays_world, project_points
from companion.world import ExplorationGrid, KnownMap

__all__ = ["footprint_cells"]


def _reaches_floor(known_map: KnownMap, c: np.ndarray, d_unit: np.ndarray, max_range_m: float) -> np.ndarray:
    """(N,) bool: the ray's first hit is at floor level."""
    origins = np.broadcast_to(c, d_unit.shape)
    r = known_map.raycast_batch(origins, d_unit, max_range_m)
    hit_z = c[2] + r * d_unit[:, 2]
    return (r < max_range_m) & (hit_z <= 0.5 * known_map.voxel_m)


def footprint_cells(
    pose: Pose,
    intrinsics: CameraIntrinsics,
    grid: ExplorationGrid,
    known_map: KnownMap,
    n_u: int = 16,
    n_v: int = 12,
    min_visible_fraction: float = 0.5,
    only_searchable: bool = True,
) -> np.ndarray:
    """Cells of the exploration grid the camera sees (see the module docstring for the rule).

    Parameters
    ----------
    pose : Pose
        Camera (= CG) pose, world ENU; use the estimate on the companion.
    intrinsics : CameraIntrinsics
    grid : ExplorationGrid
    known_map : KnownMap
    n_u, n_v : int
        Pixel sample grid (columns, rows).
    min_visible_fraction : float
        Fraction of a cell's in-image samples that must reach the floor.
    only_searchable : bool
        Drop cells that are not ``grid.searchable``.

    Returns
    -------
    ndarray of int64, shape (K,)
        Sorted explored cell ids.
    """
    c = pose.position_m
    if c[2] <= 0.0:
        return np.zeros(0, dtype=np.int64)
    r_wc = camera_rotation(pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
    w, h = intrinsics.width_px, intrinsics.height_px
    us = (np.arange(n_u) + 0.5) * w / n_u - 0.5
    vs = (np.arange(n_v) + 0.5) * h / n_v - 0.5
    uu, vv = np.meshgrid(us, vs)
    d = pixel_rays_world(np.column_stack([uu.ravel(), vv.ravel()]), r_wc, intrinsics)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d[:, 2] < -1e-6]
    if d.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    lam = -c[2] / d[:, 2]  # ray-plane: P = C + lam d on z = 0
    floor_xy = c[:2] + lam[:, None] * d[:, :2]
    max_range = float(lam.max()) + 1.0
    reach = _reaches_floor(known_map, c, d, max_range)
    ids = grid.cell_ids(floor_xy)
    inside = ids >= 0
    n_cells = grid.n_cells
    total = np.bincount(ids[inside], minlength=n_cells)
    seen = np.bincount(ids[inside], weights=reach[inside].astype(float), minlength=n_cells)
    cand = np.flatnonzero((total > 0) & (seen >= min_visible_fraction * np.maximum(total, 1)))
    if cand.size == 0:
        return np.zeros(0, dtype=np.int64)
    centres = np.column_stack([grid.centers_m[cand], np.zeros(cand.size)])
    uv, depth = project_points(centres, c, r_wc, intrinsics)
    in_img = (depth > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= h - 0.5)
    cand, centres = cand[in_img], centres[in_img]
    if cand.size == 0:
        return np.zeros(0, dtype=np.int64)
    dc = centres - c
    dist = np.linalg.norm(dc, axis=1)
    ok = _reaches_floor(known_map, c, dc / dist[:, None], float(dist.max()) + 1.0)
    cells = cand[ok]
    if only_searchable:
        cells = cells[grid.searchable[cells]]
    return np.sort(cells).astype(np.int64)
