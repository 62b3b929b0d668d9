"""Top-view rendering of a scenario (PNG through OpenCV).

Image layout: the hall is drawn at ``px_per_m`` pixels per metre, north (+y) up, with margins
for the title (top), axis ticks and scale bar (left, bottom) and the height colour bar and legend
(right); :func:`top_view_size_px` gives the image size. World (x, y) maps to pixel
(u, v) = (M_left + (x - x_min) * s, M_top + (y_max - y) * s), s = ``px_per_m``.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import cv2
import numpy as np

from companion.world.grid import ExplorationGrid
from companion.world.known_map import KnownMap
from companion.world.scenario import Box, Scenario, StartPose

__all__ = ["height_color_bgr", "render_top_view", "top_view_size_px"]

_M_LEFT, _M_RIGHT, _M_TOP, _M_BOTTOM = 64, 190, 56, 70
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_BG = (250, 250, 250)
_FLOOR = (236, 240, 242)
_GRID = (206, 210, 212)
_HATCH = (200, 200, 204)
_OUTER_WALL = (70, 62, 58)
_DOOR = (40, 150, 230)
_START = (190, 110, 30)
_TARGET = (40, 40, 215)
_TEXT = (40, 40, 40)
# height ramp stops (fraction of the ceiling, BGR): pale sand -> terracotta -> dark slate
_RAMP = (
    (0.0, (170, 215, 240)),
    (0.35, (90, 150, 215)),
    (0.7, (80, 90, 150)),
    (1.0, (70, 55, 50)),
)


def top_view_size_px(scenario: Scenario, px_per_m: float = 40) -> tuple[int, int]:
    """Image size (width_px, height_px) of :func:`render_top_view`.

    width = 64 + ceil(hall width * s) + 190,  height = 56 + ceil(hall depth * s) + 70.
    """
    w = _M_LEFT + math.ceil(scenario.hall.width_m * px_per_m - 1e-9) + _M_RIGHT
    h = _M_TOP + math.ceil(scenario.hall.depth_m * px_per_m - 1e-9) + _M_BOTTOM
    return w, h


def height_color_bgr(height_m: float, ceiling_m: float) -> tuple[int, int, int]:
    """Colour (BGR) of an obstacle of the given height: piecewise-linear ramp over h / ceiling."""
    t = min(max(height_m / ceiling_m, 0.0), 1.0)
    for (t0, c0), (t1, c1) in itertools.pairwise(_RAMP):
        if t <= t1:
            a = (t - t0) / (t1 - t0)
            return (
                round(c0[0] + a * (c1[0] - c0[0])),
                round(c0[1] + a * (c1[1] - c0[1])),
                round(c0[2] + a * (c1[2] - c0[2])),
            )
    return _RAMP[-1][1]


class _Canvas:
    def __init__(self, scenario: Scenario, px_per_m: float) -> None:
        self.s = float(px_per_m)
        self.hall = scenario.hall
        w, h = top_view_size_px(scenario, px_per_m)
        self.img = np.full((h, w, 3), _BG, dtype=np.uint8)

    def uv(self, x_m: float, y_m: float) -> tuple[int, int]:
        return (
            round(_M_LEFT + (x_m - self.hall.x_min_m) * self.s),
            round(_M_TOP + (self.hall.y_max_m - y_m) * self.s),
        )

    def rect(self, x0: float, y0: float, x1: float, y1: float, color, thickness: int = -1) -> None:
        u0, v1 = self.uv(x0, y0)
        u1, v0 = self.uv(x1, y1)
        cv2.rectangle(self.img, (u0, v0), (u1 - (thickness < 0), v1 - (thickness < 0)), color, thickness)

    def text(self, s: str, org: tuple[int, int], scale: float = 0.42, color=_TEXT, thick: int = 1,
             anchor: str = "left", halo: bool = False) -> None:  # fmt: skip
        (tw, _th), _ = cv2.getTextSize(s, _FONT, scale, thick)
        u, v = org
        if anchor == "center":
            u -= tw // 2
        elif anchor == "right":
            u -= tw
        if halo:
            cv2.putText(self.img, s, (u, v), _FONT, scale, (255, 255, 255), thick + 3, cv2.LINE_AA)
        cv2.putText(self.img, s, (u, v), _FONT, scale, color, thick, cv2.LINE_AA)


def _darker(c: tuple[int, int, int], f: float = 0.65) -> tuple[int, int, int]:
    return (int(c[0] * f), int(c[1] * f), int(c[2] * f))


def _draw_box(cv: _Canvas, box: Box, ceiling_m: float) -> None:
    color = height_color_bgr(box.height_m, ceiling_m)
    (x0, y0, _), (x1, y1, _) = box.min_m, box.max_m
    if box.on_floor:
        cv.rect(x0, y0, x1, y1, color)
        cv.rect(x0, y0, x1, y1, _darker(color), 1)
    else:  # floating (a lintel): hatched outline, the floor below stays visible
        u0, v1 = cv.uv(x0, y0)
        u1, v0 = cv.uv(x1, y1)
        sub = cv.img[v0:v1, u0:u1]
        if sub.size:
            yy, xx = np.mgrid[0 : sub.shape[0], 0 : sub.shape[1]]
            mask = ((xx + yy) % 6) < 2
            sub[mask] = color
        cv2.rectangle(cv.img, (u0, v0), (u1 - 1, v1 - 1), _darker(color), 1, cv2.LINE_AA)


def _draw_doors(cv: _Canvas, scenario: Scenario) -> None:
    for wall in scenario.walls:
        a = wall.axis
        half_t = wall.thickness_m / 2
        for door in wall.doors:
            c = door.center_m
            g0 = c[a] - door.width_m / 2
            g1 = c[a] + door.width_m / 2
            # jambs and the swing arc (full-height doors) or a dashed lintel line
            if a == 0:
                p0, p1 = (g0, c[1]), (g1, c[1])
                j0 = (cv.uv(g0, c[1] - half_t), cv.uv(g0, c[1] + half_t))
                j1 = (cv.uv(g1, c[1] - half_t), cv.uv(g1, c[1] + half_t))
            else:
                p0, p1 = (c[0], g0), (c[0], g1)
                j0 = (cv.uv(c[0] - half_t, g0), cv.uv(c[0] + half_t, g0))
                j1 = (cv.uv(c[0] - half_t, g1), cv.uv(c[0] + half_t, g1))
            cv2.line(cv.img, *j0, _DOOR, 2, cv2.LINE_AA)
            cv2.line(cv.img, *j1, _DOOR, 2, cv2.LINE_AA)
            u0, v0 = cv.uv(*p0)
            u1, v1 = cv.uv(*p1)
            if door.lintel_m is None:
                r = round(door.width_m * cv.s)
                # quarter arc swinging into the +y (or +x) side from the first jamb
                if a == 0:
                    cv2.ellipse(cv.img, (u0, v0), (r, r), 0, -90, 0, _DOOR, 1, cv2.LINE_AA)
                    cv2.line(cv.img, (u0, v0), (u0, v0 - r), _DOOR, 1, cv2.LINE_AA)
                else:
                    cv2.ellipse(cv.img, (u0, v0), (r, r), 0, -90, 0, _DOOR, 1, cv2.LINE_AA)
                    cv2.line(cv.img, (u0, v0), (u0 + r, v0), _DOOR, 1, cv2.LINE_AA)
            else:
                n = max(2, int(math.hypot(u1 - u0, v1 - v0) // 6))
                for k in range(0, n, 2):
                    a0, a1 = k / n, min((k + 1) / n, 1.0)
                    q0 = (int(u0 + a0 * (u1 - u0)), int(v0 + a0 * (v1 - v0)))
                    q1 = (int(u0 + a1 * (u1 - u0)), int(v0 + a1 * (v1 - v0)))
                    cv2.line(cv.img, q0, q1, _DOOR, 2, cv2.LINE_AA)


def _draw_start(cv: _Canvas, i: int, st: StartPose, extra: bool) -> None:
    u, v = cv.uv(st.x_m, st.y_m)
    r = max(4, round(0.18 * cv.s))
    color = _START if not extra else (150, 150, 60)
    tip = cv.uv(st.x_m + 0.55 * math.cos(st.yaw_rad), st.y_m + 0.55 * math.sin(st.yaw_rad))
    cv2.arrowedLine(cv.img, (u, v), tip, color, 2, cv2.LINE_AA, tipLength=0.35)
    cv2.circle(cv.img, (u, v), r, color, -1, cv2.LINE_AA)
    cv2.circle(cv.img, (u, v), r, (255, 255, 255), 1, cv2.LINE_AA)
    cv.text(f"U{i}", (u, v + r + 14), 0.42, color, 1, "center", halo=True)


def _draw_target(cv: _Canvas, name: str, x_m: float, y_m: float, tag_id: int, tag_size_m: float) -> None:
    u, v = cv.uv(x_m, y_m)
    half = max(5, round(tag_size_m * cv.s / 2))
    cv2.rectangle(cv.img, (u - half, v - half), (u + half, v + half), (0, 0, 0), -1)
    q = max(2, half // 2)
    cv2.rectangle(cv.img, (u - q, v - q), (u, v), (255, 255, 255), -1)
    cv2.rectangle(cv.img, (u, v), (u + q // 2 + 1, v + q // 2 + 1), (255, 255, 255), -1)
    cv2.circle(cv.img, (u, v), int(half * 1.9), _TARGET, 2, cv2.LINE_AA)
    cv.text(f"{name}  tag {tag_id}", (u + int(half * 1.9) + 4, v - int(half * 1.9)), 0.48, _TARGET, 1,
            halo=True)  # fmt: skip
    cv.text(f"({x_m:g}, {y_m:g})", (u + int(half * 1.9) + 4, v - int(half * 1.9) + 16), 0.38, _TARGET,
            1, halo=True)  # fmt: skip


def _nice_step(px_per_m: float, min_px: float) -> float:
    for step in (0.5, 1.0, 2.0, 5.0, 10.0, 20.0):
        if step * px_per_m >= min_px:
            return step
    return 50.0


def render_top_view(
    scenario: Scenario,
    known_map: KnownMap | None = None,
    grid: ExplorationGrid | None = None,
    path_png: str | Path | None = None,
    px_per_m: float = 40,
    n_uavs: int | None = None,
    slice_z_m: float = 1.0,
) -> np.ndarray:
    """Render a scenario seen from above and optionally write it as a PNG.

    Drawn: the floor with the exploration grid (non-searchable cells hatched), obstacles filled
    with a colour ramp by height (colour bar on the right), lintels hatched, door gaps with
    jambs and a swing arc (full height) or a dashed line (under a lintel), the UAV start poses
    (disc and heading arrow, labelled U0, U1, ...), the targets (tag symbol, name, tag id,
    position), axis ticks in metres, a scale bar and a legend.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    known_map : KnownMap, optional
        When given, the outline of its occupancy slice at ``slice_z_m`` is overlaid (magenta),
        which shows the voxelisation the UAVs fly against.
    grid : ExplorationGrid, optional
        The exploration grid; default ``ExplorationGrid(scenario)``.
    path_png : str or Path, optional
        Where to write the PNG (parent directories are created).
    px_per_m : float
        Scale, pixels per metre.
    n_uavs : int, optional
        Draw ``scenario.starts_for(n_uavs)`` instead of the file's starts.
    slice_z_m : float
        Height of the overlaid occupancy slice, metres.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
        The BGR image, (W, H) = :func:`top_view_size_px`.
    """
    if px_per_m <= 0:
        raise ValueError(f"px_per_m must be > 0, got {px_per_m}")
    hall = scenario.hall
    grid = ExplorationGrid(scenario) if grid is None else grid
    cv = _Canvas(scenario, px_per_m)
    s = cv.s

    # outer walls and floor
    u0, v0 = cv.uv(hall.x_min_m, hall.y_max_m)
    u1, v1 = cv.uv(hall.x_max_m, hall.y_min_m)
    band = max(4, round(0.15 * s))
    cv2.rectangle(cv.img, (u0 - band, v0 - band), (u1 + band - 1, v1 + band - 1), _OUTER_WALL, -1)
    cv2.rectangle(cv.img, (u0, v0), (u1 - 1, v1 - 1), _FLOOR, -1)

    # exploration grid: hatch non-searchable cells, then grid lines
    for cid in np.flatnonzero(~grid.searchable):
        x0, y0, x1, y1 = grid.bounds_m[cid]
        a0, b1 = cv.uv(x0, y0)
        a1, b0 = cv.uv(x1, y1)
        sub = cv.img[b0:b1, a0:a1]
        if sub.size:
            yy, xx = np.mgrid[b0:b1, a0:a1]
            sub[((xx - yy) % 8) == 0] = _HATCH
    for c in range(1, grid.n_cols):
        u, _ = cv.uv(hall.x_min_m + c * grid.cell_size_m, 0.0)
        cv2.line(cv.img, (u, v0), (u, v1 - 1), _GRID, 1)
    for r in range(1, grid.n_rows):
        _, v = cv.uv(0.0, hall.y_min_m + r * grid.cell_size_m)
        cv2.line(cv.img, (u0, v), (u1 - 1, v), _GRID, 1)

    # obstacles, low first so tall ones stay on top; floating boxes last
    for box in sorted(scenario.boxes, key=lambda b: (not b.on_floor, b.height_m)):
        _draw_box(cv, box, hall.ceiling_m)
    _draw_doors(cv, scenario)

    if known_map is not None:
        sl = known_map.occupancy_slice(slice_z_m)  # (nx, ny), x right, y up
        img_sl = np.ascontiguousarray(np.flipud(sl.T).astype(np.uint8) * 255)
        w_px, h_px = u1 - u0, v1 - v0
        img_sl = cv2.resize(img_sl, (w_px, h_px), interpolation=cv2.INTER_NEAREST)
        contours, _ = cv2.findContours(img_sl, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(cv.img, contours, -1, (200, 40, 200), 1, cv2.LINE_AA, offset=(u0, v0))

    # starts and targets
    starts = scenario.starts_for(n_uavs) if n_uavs is not None else list(scenario.starts)
    for i, st in enumerate(starts):
        _draw_start(cv, i, st, extra=i >= len(scenario.starts))
    for t in scenario.targets.values():
        _draw_target(cv, t.name, t.x_m, t.y_m, t.tag_id, t.tag_size_m)

    # axis ticks
    step = _nice_step(s, 34)
    x = math.ceil(hall.x_min_m / step) * step
    while x <= hall.x_max_m + 1e-9:
        u, _ = cv.uv(x, 0.0)
        cv2.line(cv.img, (u, v1 + band), (u, v1 + band + 5), _TEXT, 1)
        cv.text(f"{x:g}", (u, v1 + band + 19), 0.4, _TEXT, 1, "center")
        x += step
    y = math.ceil(hall.y_min_m / step) * step
    while y <= hall.y_max_m + 1e-9:
        _, v = cv.uv(0.0, y)
        cv2.line(cv.img, (u0 - band - 5, v), (u0 - band, v), _TEXT, 1)
        cv.text(f"{y:g}", (u0 - band - 8, v + 4), 0.4, _TEXT, 1, "right")
        y += step
    cv.text("x [m]", (u1, v1 + band + 38), 0.42, _TEXT, 1, "right")
    cv.text("y [m]", (8, v0 - band - 8), 0.42, _TEXT)

    # scale bar
    bar_m = _nice_step(s, 80)
    by = v1 + band + 40
    bx = u0
    cv2.rectangle(cv.img, (bx, by), (bx + int(bar_m * s), by + 6), _TEXT, -1)
    cv2.rectangle(cv.img, (bx + int(bar_m * s / 2), by + 1), (bx + int(bar_m * s) - 1, by + 5), _BG, -1)
    cv.text(f"{bar_m:g} m", (bx + int(bar_m * s) + 8, by + 8), 0.42, _TEXT)

    # title
    cv.text(scenario.name, (u0 - band, 24), 0.62, _TEXT, 2)
    subtitle = (
        f"hall {hall.width_m:g} x {hall.depth_m:g} m, ceiling {hall.ceiling_m:g} m, "
        f"{grid.n_searchable}/{grid.n_cells} searchable cells of {grid.cell_size_m:g} m"
    )
    cv.text(subtitle, (u0 - band, 44), 0.4, (90, 90, 90))

    # colour bar
    cb_x = u1 + band + 26
    cb_w = 16
    cb_top, cb_bot = v0, v0 + min(v1 - v0, 220)
    for v in range(cb_top, cb_bot):
        h = hall.ceiling_m * (cb_bot - v) / (cb_bot - cb_top)
        cv2.line(cv.img, (cb_x, v), (cb_x + cb_w, v), height_color_bgr(h, hall.ceiling_m), 1)
    cv2.rectangle(cv.img, (cb_x, cb_top), (cb_x + cb_w, cb_bot), _TEXT, 1)
    cv.text("height", (cb_x - 4, cb_top - 10), 0.4, _TEXT)
    n_ticks = max(2, int(hall.ceiling_m / 0.5))
    tick_step = hall.ceiling_m / n_ticks if hall.ceiling_m / n_ticks >= 0.5 else 0.5
    h = 0.0
    while h <= hall.ceiling_m + 1e-9:
        v = round(cb_bot - (cb_bot - cb_top) * h / hall.ceiling_m)
        cv2.line(cv.img, (cb_x + cb_w, v), (cb_x + cb_w + 4, v), _TEXT, 1)
        cv.text(f"{h:.1f} m", (cb_x + cb_w + 8, v + 4), 0.38, _TEXT)
        h += tick_step

    # legend
    ly = cb_bot + 36
    lx = cb_x - 6
    cv2.circle(cv.img, (lx + 6, ly - 4), 6, _START, -1, cv2.LINE_AA)
    cv.text("UAV start", (lx + 20, ly), 0.4, _TEXT)
    ly += 22
    cv2.rectangle(cv.img, (lx, ly - 10), (lx + 12, ly + 2), (0, 0, 0), -1)
    cv2.circle(cv.img, (lx + 6, ly - 4), 11, _TARGET, 2, cv2.LINE_AA)
    cv.text("target (tag36h11)", (lx + 20, ly), 0.4, _TEXT)
    ly += 22
    cv2.line(cv.img, (lx, ly - 4), (lx + 12, ly - 4), _DOOR, 2, cv2.LINE_AA)
    cv2.ellipse(cv.img, (lx, ly - 4), (12, 12), 0, -90, 0, _DOOR, 1, cv2.LINE_AA)
    cv.text("door", (lx + 20, ly), 0.4, _TEXT)
    ly += 22
    for k in range(0, 12, 4):
        cv2.line(cv.img, (lx + k, ly - 4), (lx + k + 2, ly - 4), _DOOR, 2, cv2.LINE_AA)
    cv.text("door under lintel", (lx + 20, ly), 0.4, _TEXT)
    ly += 22
    for k in range(0, 12, 4):
        cv2.line(cv.img, (lx + k, ly + 2), (lx + k + 8, ly - 8), _HATCH, 1)
    cv2.rectangle(cv.img, (lx, ly - 9), (lx + 12, ly + 2), _GRID, 1)
    cv.text("not searchable", (lx + 20, ly), 0.4, _TEXT)
    if known_map is not None:
        ly += 22
        cv2.line(cv.img, (lx, ly - 4), (lx + 12, ly - 4), (200, 40, 200), 1)
        cv.text(f"voxels at z={slice_z_m:g} m", (lx + 20, ly), 0.4, _TEXT)

    if path_png is not None:
        out = Path(path_png)
        out.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(out), cv.img):
            raise OSError(f"cv2.imwrite failed for {out}")
    return cv.img
