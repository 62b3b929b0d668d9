"""The solid faces the simulated camera draws: the boxes' faces, the near-plane clip, the conservative cull.

:class:`sitl_harness.camera.CameraRenderer` fills every face of the hall's shell and of the obstacle boxes that
faces the camera, clipped to the near plane :data:`NEAR_M` (:func:`clip_near`, Sutherland-Hodgman). Most faces
are behind the camera or beyond the image: :func:`box_faces` builds every box's faces once and
:func:`may_reach_image` drops, in one vectorised and conservative pass, those the per-face drawing would certainly
not draw, so the frame stays the one drawing every face gives. This is the geometry of that drawing, apart from
the renderer's state and its images.
"""

from __future__ import annotations

import numpy as np

__all__ = ["NEAR_M", "box_faces", "clip_near", "may_reach_image"]

#: Near clipping plane along the optical axis, metres.
NEAR_M = 0.02


def clip_near(poly_c: np.ndarray, near_m: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a camera-frame polygon (K, 3) to the half-space z >= near."""
    out: list[np.ndarray] = []
    k = poly_c.shape[0]
    for i in range(k):
        a, b = poly_c[i], poly_c[(i + 1) % k]
        ina, inb = a[2] >= near_m, b[2] >= near_m
        if ina:
            out.append(a)
        if ina != inb:
            s = (near_m - a[2]) / (b[2] - a[2])  # a + s (b - a) lies on z = near
            out.append(a + s * (b - a))
    return np.array(out).reshape(-1, 3)


def box_faces(box_min: np.ndarray, box_max: np.ndarray, box_shade: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every box's six faces as :meth:`sitl_harness.camera.CameraRenderer._draw_box` builds them, shape
    (B, 6, 4, 3), and their shades (B, 6): faces -x, +x, -y, +y, bottom (z min), top (z max), so face 2 a (the
    camera below the box's min along axis a) or 2 a + 1 (above its max) is the face of axis a it sees."""
    n = box_min.shape[0]
    x0, y0, z0 = box_min[:, 0], box_min[:, 1], box_min[:, 2]
    x1, y1, z1 = box_max[:, 0], box_max[:, 1], box_max[:, 2]

    def quad(*corners: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
        return np.stack([np.stack(p, axis=-1) for p in corners], axis=1)  # (B, 4, 3)

    faces = np.stack([
        quad((x0, y0, z0), (x0, y1, z0), (x0, y1, z1), (x0, y0, z1)),
        quad((x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)),
        quad((x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)),
        quad((x0, y1, z0), (x1, y1, z0), (x1, y1, z1), (x0, y1, z1)),
        quad((x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0)),
        quad((x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)),
    ], axis=1).reshape(n, 6, 4, 3)
    top, side_x, side_y, bottom = (box_shade[:, i] for i in range(4))
    shade = np.stack([side_x, side_x, side_y, side_y, bottom, top], axis=1).reshape(n, 6)
    return faces, shade


#: :func:`may_reach_image`'s safety margins: a vertex this close to the near plane (m), a face this close to the
#: image (px), is left to the exact test. Rounding differs between the batched and the per-face arithmetic by far
#: less (ulps: at most ~1e-2 px at the near plane).
_CULL_NEAR_TOL_M = 1e-7
_CULL_MARGIN_PX = 2.0


def may_reach_image(polys_w: np.ndarray, c: np.ndarray, r_wc: np.ndarray, k: np.ndarray, w: int, h: int) -> np.ndarray:
    """Which world quads (F, 4, 3) :meth:`sitl_harness.camera.CameraRenderer._fill_face` might draw, shape (F,)
    bool; False only where it certainly draws nothing.

    The same computation as ``_fill_face`` for all faces at once: the near-plane clip's vertices are the quad's
    vertices in front of the plane and the crossings of the edges that cross it (Sutherland-Hodgman), and a face is
    drawn unless its clipped polygon is empty or its projection lies wholly beyond one edge of the image. The test
    here is conservative by :data:`_CULL_NEAR_TOL_M` and :data:`_CULL_MARGIN_PX`, so the faces it keeps are
    decided by ``_fill_face`` itself and the image is the same as drawing every face.
    """
    if polys_w.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    pc = np.einsum("fkj,ji->fki", polys_w - c, r_wc)
    z = pc[..., 2]
    undecided = (np.abs(z - NEAR_M) <= _CULL_NEAR_TOL_M).any(axis=1)
    front = z >= NEAR_M
    a, b = pc, np.roll(pc, -1, axis=1)
    cross = front != np.roll(front, -1, axis=1)
    dz = np.where(cross, b[..., 2] - a[..., 2], 1.0)
    s = np.where(cross, (NEAR_M - a[..., 2]) / dz, 0.0)
    pts = np.concatenate([pc, a + s[..., None] * (b - a)], axis=1)  # (F, 8, 3)
    use = np.concatenate([front, cross], axis=1)
    zp = np.where(use, np.maximum(pts[..., 2], NEAR_M), 1.0)
    u = k[0, 0] * pts[..., 0] / zp + k[0, 2]
    v = k[1, 1] * pts[..., 1] / zp + k[1, 2]
    m = _CULL_MARGIN_PX
    beyond = (
        np.where(use, u, -np.inf).max(axis=1) < -m
    ) | (np.where(use, u, np.inf).min(axis=1) > w + m) | (
        np.where(use, v, -np.inf).max(axis=1) < -m
    ) | (np.where(use, v, np.inf).min(axis=1) > h + m)
    return undecided | (use.any(axis=1) & ~beyond)
