"""The exploration grid: square floor cells over the hall, the unit of "explored" in the search.

Cell ids are row-major from the hall's south-west corner::

    col = floor((x - x_min) / c),   row = floor((y - y_min) / c),   id = row * n_cols + col

with c the cell size; the last column / row is clipped to the hall when its extent is not a
multiple of c. Points outside the hall have id -1.

A cell is *searchable* (a target could lie there) when at least ``min_free_fraction`` (default
50 %) of its floor is free and its centre is: the floor is sampled on the scenario's voxel lattice (sample
centres x_min + (i + 1/2) v, y_min + (j + 1/2) v), and a sample, or the centre, is blocked when it lies in
the footprint of a box standing on the floor (walls, pillars, furniture; lintels do not block the floor).
The camera explores a cell only when it sees the floor at its centre (:func:`companion.vision.footprint_cells`),
so a cell whose centre lies under a wall or a box could never be explored: its share of the target belief
stayed, and drew the team to it for the rest of the mission (scenario two has 24 such cells, along the room walls
and the office wall and under a cabinet; UAVs hovered beside them for hundreds of seconds).
"""

from __future__ import annotations

import math

import numpy as np

from companion.world.scenario import Scenario

__all__ = ["ExplorationGrid"]


class ExplorationGrid:
    """Square floor cells over a scenario's hall.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    cell_size_m : float, optional
        Cell edge, metres; default ``scenario.cell_size_m``.
    min_free_fraction : float
        A cell is searchable when at least this fraction of its floor is free.

    Attributes
    ----------
    n_cols, n_rows : int
        Cells along x and y.
    free_fraction : ndarray of float, shape (n_cells,)
        Free fraction of each cell's floor.
    searchable : ndarray of bool, shape (n_cells,)
        ``free_fraction >= min_free_fraction`` and the centre free.
    centers_m : ndarray of float, shape (n_cells, 2)
        Cell centres (of the clipped cell), metres.
    """

    def __init__(
        self, scenario: Scenario, cell_size_m: float | None = None, min_free_fraction: float = 0.5
    ) -> None:
        c = float(scenario.cell_size_m if cell_size_m is None else cell_size_m)
        if not c > 0:
            raise ValueError(f"cell_size_m must be > 0, got {cell_size_m!r}")
        hall = scenario.hall
        self.scenario = scenario
        self.cell_size_m = c
        self.min_free_fraction = float(min_free_fraction)
        self.x_min_m, self.y_min_m = hall.x_min_m, hall.y_min_m
        self.x_max_m, self.y_max_m = hall.x_max_m, hall.y_max_m
        self.n_cols = math.ceil(hall.width_m / c - 1e-9)
        self.n_rows = math.ceil(hall.depth_m / c - 1e-9)

        ids = np.arange(self.n_cells)
        rows, cols = np.divmod(ids, self.n_cols)
        x0 = self.x_min_m + cols * c
        y0 = self.y_min_m + rows * c
        x1 = np.minimum(x0 + c, self.x_max_m)
        y1 = np.minimum(y0 + c, self.y_max_m)
        self.bounds_m = np.column_stack([x0, y0, x1, y1])  # (n_cells, 4): x0, y0, x1, y1
        self.centers_m = np.column_stack([(x0 + x1) / 2, (y0 + y1) / 2])

        # floor samples on the voxel lattice
        v = min(scenario.voxel_m, c / 4)
        xs = self.x_min_m + (np.arange(math.ceil(hall.width_m / v - 1e-9)) + 0.5) * v
        ys = self.y_min_m + (np.arange(math.ceil(hall.depth_m / v - 1e-9)) + 0.5) * v
        xs = xs[xs < self.x_max_m]
        ys = ys[ys < self.y_max_m]
        blocked = np.zeros((xs.size, ys.size), dtype=bool)
        centre_free = np.ones(self.n_cells, dtype=bool)
        for b in scenario.boxes:
            if not b.on_floor:
                continue
            ix = (xs >= b.min_m[0]) & (xs < b.max_m[0])
            iy = (ys >= b.min_m[1]) & (ys < b.max_m[1])
            blocked[np.ix_(ix, iy)] = True
            centre_free &= ~np.all((self.centers_m >= b.min_m[:2]) & (self.centers_m < b.max_m[:2]), axis=1)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        sample_ids = self.cell_ids(np.column_stack([gx.ravel(), gy.ravel()]))
        total = np.bincount(sample_ids, minlength=self.n_cells)
        free = np.bincount(sample_ids, weights=(~blocked).ravel().astype(float), minlength=self.n_cells)
        self.free_fraction = np.where(total > 0, free / np.maximum(total, 1), 0.0)
        self.searchable = (self.free_fraction >= self.min_free_fraction) & centre_free

    @property
    def n_cells(self) -> int:
        """Number of cells, n_rows * n_cols."""
        return self.n_rows * self.n_cols

    @property
    def n_searchable(self) -> int:
        """Number of searchable cells."""
        return int(np.count_nonzero(self.searchable))

    def cell_ids(self, xy_m: np.ndarray) -> np.ndarray:
        """Cell ids of points (row-major, -1 outside the hall).

        Parameters
        ----------
        xy_m : array_like, shape (N, 2)
            Points, metres.

        Returns
        -------
        ndarray of int64, shape (N,)
        """
        p = np.asarray(xy_m, dtype=float).reshape(-1, 2)
        with np.errstate(invalid="ignore"):
            col = np.floor((p[:, 0] - self.x_min_m) / self.cell_size_m)
            row = np.floor((p[:, 1] - self.y_min_m) / self.cell_size_m)
            inside = (
                (p[:, 0] >= self.x_min_m)
                & (p[:, 0] < self.x_max_m)
                & (p[:, 1] >= self.y_min_m)
                & (p[:, 1] < self.y_max_m)
            )
        col = np.clip(np.nan_to_num(col), 0, self.n_cols - 1).astype(np.int64)
        row = np.clip(np.nan_to_num(row), 0, self.n_rows - 1).astype(np.int64)
        return np.where(inside, row * self.n_cols + col, -1)

    def cell_id(self, x_m: float, y_m: float) -> int:
        """Cell id of one point, -1 outside the hall."""
        return int(self.cell_ids(np.array([[x_m, y_m]]))[0])

    def _check(self, cell_id: int) -> int:
        if isinstance(cell_id, bool) or not 0 <= int(cell_id) < self.n_cells:
            raise IndexError(f"cell id {cell_id!r} out of range 0..{self.n_cells - 1}")
        return int(cell_id)

    def cell_center(self, cell_id: int) -> tuple[float, float]:
        """Centre (x, y) in metres of a cell (of its clipped rectangle at the hall's edges)."""
        cx, cy = self.centers_m[self._check(cell_id)]
        return float(cx), float(cy)

    def cell_rc(self, cell_id: int) -> tuple[int, int]:
        """(row, col) of a cell: row = id // n_cols (along y), col = id % n_cols (along x)."""
        r, c = divmod(self._check(cell_id), self.n_cols)
        return r, c

    def cell_bounds(self, cell_id: int) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of a cell, metres."""
        x0, y0, x1, y1 = self.bounds_m[self._check(cell_id)]
        return float(x0), float(y0), float(x1), float(y1)
