"""The textures the simulated camera warps onto the floor: the procedural floor and the targets' AprilTags.

:class:`sitl_harness.camera.CameraRenderer` draws the floor as one perspective warp of a level of
:func:`floor_pyramid` (a seeded tile texture and its mip levels) and each target as a supersampled warp of
:func:`tag_texture` (the 36h11 marker with its white margin of :data:`TAG_MARGIN_CELLS` cells). Both are built once
and cached, shared by every UAV's renderer; they are a module of their own because they are images made once,
not the per-frame drawing.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

__all__ = ["TAG_MARGIN_CELLS", "floor_pyramid", "tag_texture"]

#: White margin around the tag's black square, in tag cells (a 36h11 black square is 8 cells).
TAG_MARGIN_CELLS = 2
_TAG_BLACK = 28
_TAG_WHITE = 228
_TAG_PX_PER_CELL = 16


@functools.lru_cache(maxsize=8)
def floor_pyramid(
    x_min_m: float, y_min_m: float, width_m: float, depth_m: float, texel_m: float, seed: int
) -> tuple[np.ndarray, ...]:
    """Procedural floor texture and its mip levels (row j <-> y = y_min + (j + 1/2) texel)."""
    rng = np.random.default_rng(seed)
    nx = math.ceil(width_m / texel_m)
    ny = math.ceil(depth_m / texel_m)
    tile_m = 0.6
    grout_m = 0.008
    xs = (np.arange(nx) + 0.5) * texel_m
    ys = (np.arange(ny) + 0.5) * texel_m
    tx = (xs // tile_m).astype(np.int64)
    ty = (ys // tile_m).astype(np.int64)
    shades = rng.normal(128.0, 10.0, size=(ty.max() + 1, tx.max() + 1)).astype(np.float32)
    tex = shades[ty[:, None], tx[None, :]]
    grout_x = (xs % tile_m) < grout_m
    grout_y = (ys % tile_m) < grout_m
    tex[:, grout_x] = 92.0
    tex[grout_y, :] = 92.0

    def mottle(cell_m: float, amp: float) -> np.ndarray:
        small = rng.normal(0.0, amp, size=(max(2, int(depth_m / cell_m) + 2), max(2, int(width_m / cell_m) + 2)))
        return cv2.resize(small.astype(np.float32), (nx, ny), interpolation=cv2.INTER_CUBIC)

    tex += mottle(2.0, 9.0)
    tex += mottle(0.25, 5.0)
    tex += rng.normal(0.0, 4.0, size=tex.shape).astype(np.float32)
    levels = [np.clip(tex, 0, 255).astype(np.uint8)]
    while texel_m * 2 ** len(levels) <= 0.08 and min(levels[-1].shape) > 8:
        levels.append(cv2.pyrDown(levels[-1]))
    return tuple(levels)


@functools.lru_cache(maxsize=64)
def tag_texture(tag_id: int) -> np.ndarray:
    """The tag with its white margin, (12 * 16, 12 * 16) uint8 at 16 px per cell."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    n_in = 8 * _TAG_PX_PER_CELL
    marker = cv2.aruco.generateImageMarker(dictionary, int(tag_id), n_in, borderBits=1)
    pad = TAG_MARGIN_CELLS * _TAG_PX_PER_CELL
    marker = cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    return np.where(marker > 127, _TAG_WHITE, _TAG_BLACK).astype(np.uint8)
