"""Each UAV's downward camera, rendered from ground truth.

Camera model
------------
A pinhole camera at the CG looking straight down (:mod:`companion.vision.geometry` holds the one
definition of the mount): optical axis = body +z (down), image x = body right, image y = body back
(the top of the image looks forward). Intrinsics of the ideal W x H camera with horizontal field
of view ``hfov``::

    fx = fy = (W / 2) / tan(hfov / 2),   cx = (W - 1) / 2,   cy = (H - 1) / 2

Pixel convention: OpenCV's (integer coordinates are pixel centres), everywhere, including the
supersampled tag: a hi-res pixel grid s times finer maps as ``x_s = s (x + 1/2) - 1/2``.

What is drawn, back to front
----------------------------
1. The floor: a seeded procedural texture (tiles with grout lines, per-tile shade, low- and
   mid-frequency mottling, grain; nothing tag-like) over the hall, stored as a mip pyramid. A floor
   point (x, y, 0) maps to the image by the plane homography::

       [u, v, 1]^T ~ H_fi [x, y, 1]^T,   H_fi = K [r1 r2 t],   R_cw = R_wc^T = [r1 r2 r3],  t = -R_cw C

   so the floor is one ``cv2.warpPerspective`` of the texture level whose texel best matches the
   ground footprint of a pixel (z / fx at nadir), which keeps it alias-free.
2. Each target's AprilTag 36h11 (pattern from ``cv2.aruco.generateImageMarker``, black square of
   edge ``tag_size_m``, a white margin of :data:`TAG_MARGIN_CELLS` cells around it) lying flat on the
   floor, axis-aligned: the top of the marker image faces +y (north), its right +x (east). It is
   warped into its bounding box at :attr:`CameraModel.tag_supersample` x resolution (nearest texel,
   exact cell edges), averaged down with ``INTER_AREA`` and alpha-composited.
3. The hall's outer walls and ceiling, then the obstacle boxes, farthest first (horizontal distance
   from the camera to the box footprint): each face that faces the camera (back-face culling) is
   clipped to the near plane z_c >= :data:`NEAR_M` (Sutherland-Hodgman), projected with the
   pinhole model and filled with a per-box, per-orientation shade (``cv2.fillConvexPoly``,
   anti-aliased, 1/16 px vertices). A box top therefore hides the floor (and the tag) under it,
   and a wall's side hides the floor behind it. The ordering is exact whenever the boxes' footprints
   do not interleave along a viewing direction, which holds for the shipped scenarios' layouts
   except at rare grazing views. Most faces are behind the camera or beyond the image: one vectorised,
   conservative pass (:func:`~sitl_harness.camera_faces.may_reach_image`) drops those first, and the rest are
   clipped and drawn one by one, so the frame is the one drawing every face gives (``CameraRenderer(cull=False)``,
   tested).

Imaging: exposure gain (saturating), Gaussian blur (``blur_sigma_px``) and additive Gaussian noise
(``noise_sigma``, from a seeded bank of pre-drawn noise images at random offsets: a fresh draw per
frame would cost 3 ms). A camera inside an obstacle sees a black frame.

This module is the camera model and the renderer, which composes a frame; the textures it warps are
:mod:`sitl_harness.camera_textures`, the faces' geometry (the boxes' faces, the clip, the cull)
:mod:`sitl_harness.camera_faces`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.vision.geometry import CameraIntrinsics, Pose, camera_rotation, project_points
from companion.world import KnownMap, Scenario, Target
from sitl_harness.camera_faces import NEAR_M, box_faces, clip_near, may_reach_image
from sitl_harness.camera_textures import TAG_MARGIN_CELLS, floor_pyramid, tag_texture

__all__ = ["NEAR_M", "TAG_MARGIN_CELLS", "CameraModel", "CameraRenderer", "random_pose_seeing", "tag_corners_world"]

_NOISE_BANK = 6
_NOISE_PAD = 64


@dataclass(frozen=True)
class CameraModel:
    """The simulated downward camera.

    Attributes
    ----------
    width_px, height_px : int
        Image size, pixels.
    hfov_deg : float
        Horizontal field of view, degrees.
    blur_sigma_px : float
        Gaussian blur (optics, slight motion), pixels; 0 disables it.
    noise_sigma : float
        Additive Gaussian noise, grey levels; 0 disables it.
    tag_supersample : int
        Supersampling factor of the tag (anti-aliasing).
    """

    width_px: int = 640
    height_px: int = 480
    hfov_deg: float = 70.0
    blur_sigma_px: float = 0.6
    noise_sigma: float = 2.5
    tag_supersample: int = 4

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Ideal pinhole intrinsics (see the module docstring)."""
        return CameraIntrinsics.from_hfov(self.width_px, self.height_px, self.hfov_deg)

    @property
    def K(self) -> np.ndarray:
        """Camera matrix, shape (3, 3)."""
        return self.intrinsics.K


def tag_corners_world(target: Target, margin_cells: float = 0.0) -> np.ndarray:
    """World corners of a target's tag, shape (4, 3), in OpenCV marker order TL, TR, BR, BL.

    ``margin_cells = 0`` gives the black square (edge ``tag_size_m``); ``TAG_MARGIN_CELLS`` the
    printed sheet with its white margin. TL is the north-west corner (marker image top = +y).
    """
    h = target.tag_size_m * (0.5 + margin_cells / 8.0)
    x, y = target.x_m, target.y_m
    return np.array([[x - h, y + h, 0.0], [x + h, y + h, 0.0], [x + h, y - h, 0.0], [x - h, y - h, 0.0]])



class CameraRenderer:
    """Renders a UAV's downward camera from the true pose.

    Parameters
    ----------
    scenario : Scenario
    known_map : KnownMap or None
        Used to black out the frame when the camera is inside an obstacle.
    camera : CameraModel
    seed : int
        Seeds the world's look: the floor texture and the box shades. Give every UAV of a mission
        the same ``seed`` (they fly over the same floor; the texture is then built once and shared).
    noise_seed : int or None
        Seeds this camera's noise (default: ``seed``); give each UAV its own.
    texel_m : float
        Floor texture resolution, metres per texel.
    cull : bool
        Reject the faces that cannot reach the image in one vectorised pass before drawing the rest one by one
        (the default). False draws every box face by face, the reference the culled path is tested against: both
        give the same pixels.
    """

    def __init__(
        self,
        scenario: Scenario,
        known_map: KnownMap | None = None,
        camera: CameraModel | None = None,
        seed: int = 0,
        texel_m: float = 0.005,
        noise_seed: int | None = None,
        cull: bool = True,
    ) -> None:
        self.scenario = scenario
        self.known_map = known_map
        self.camera = camera or CameraModel()
        self.intrinsics = self.camera.intrinsics
        self.K = self.intrinsics.K
        hall = scenario.hall
        self.texel_m = float(texel_m)
        self._levels = floor_pyramid(hall.x_min_m, hall.y_min_m, hall.width_m, hall.depth_m, self.texel_m, seed)
        world_rng = np.random.default_rng(seed + 7_919)
        self._noise_seed = seed if noise_seed is None else noise_seed
        self._rng = np.random.default_rng([self._noise_seed, 104_729])
        w, h = self.camera.width_px, self.camera.height_px
        sigma = float(self.camera.noise_sigma)
        if sigma > 0:
            bank = self._rng.normal(0.0, sigma, size=(_NOISE_BANK, h + _NOISE_PAD, w + _NOISE_PAD))
            noise = np.clip(np.rint(bank), -127, 127).astype(np.int16)
            # the bank split by sign, so that adding it is two saturating uint8 operations (clip(img + n, 0, 255)
            # = img (+) max(n, 0) (-) max(-n, 0), one of the two being 0 at every pixel)
            self._noise: tuple[np.ndarray, np.ndarray] | None = (
                np.maximum(noise, 0).astype(np.uint8), np.maximum(-noise, 0).astype(np.uint8))
        else:
            self._noise = None
        # solids: the obstacle boxes, then the hall shell (walls and ceiling, seen from inside)
        boxes = [b for b in scenario.boxes]
        self._box_min = np.array([b.min_m for b in boxes], dtype=float).reshape(-1, 3)
        self._box_max = np.array([b.max_m for b in boxes], dtype=float).reshape(-1, 3)
        base = world_rng.uniform(70.0, 200.0, size=len(boxes))
        # shade per face orientation: top, then +-x sides, +-y sides, bottom (fixed "light")
        self._box_shade = np.column_stack([base, base * 0.78, base * 0.66, base * 0.5]).clip(0, 255)
        corners = []
        for lo, hi in zip(self._box_min, self._box_max, strict=True):
            corners.append([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        self._box_corners = np.array(corners, dtype=float).reshape(-1, 8, 3)
        self.cull = bool(cull)
        self._box_faces, self._box_face_shade = box_faces(self._box_min, self._box_max, self._box_shade)
        x0, x1, y0, y1, zc = hall.x_min_m, hall.x_max_m, hall.y_min_m, hall.y_max_m, hall.ceiling_m
        self._shell = [
            (np.array([[x0, y0, 0], [x0, y1, 0], [x0, y1, zc], [x0, y0, zc]], float), 150.0),
            (np.array([[x1, y0, 0], [x1, y1, 0], [x1, y1, zc], [x1, y0, zc]], float), 140.0),
            (np.array([[x0, y0, 0], [x1, y0, 0], [x1, y0, zc], [x0, y0, zc]], float), 160.0),
            (np.array([[x0, y1, 0], [x1, y1, 0], [x1, y1, zc], [x0, y1, zc]], float), 170.0),
            (np.array([[x0, y0, zc], [x1, y0, zc], [x1, y1, zc], [x0, y1, zc]], float), 200.0),
        ]
        self._shell_faces = np.array([poly for poly, _ in self._shell]).reshape(-1, 4, 3)
        self._shell_shade = np.array([shade for _, shade in self._shell], dtype=float)
        self._targets = list(scenario.targets.values())

    # ------------------------------------------------------------------ public
    def render(
        self,
        pos_enu_m: np.ndarray | tuple[float, float, float],
        roll_rad: float,
        pitch_rad: float,
        yaw_enu_rad: float,
        exposure: float = 1.0,
        frame_index: int | None = None,
    ) -> np.ndarray:
        """One grey frame.

        Parameters
        ----------
        pos_enu_m : array_like, shape (3,)
            True CG (= camera centre) position, world ENU, metres.
        roll_rad, pitch_rad : float
            True attitude, PX4 convention (FRD body, NED Euler angles).
        yaw_enu_rad : float
            True ENU yaw (counter-clockwise from east).
        exposure : float
            Gain applied before noise (1 = nominal), saturating at 255.
        frame_index : int or None
            When given, the frame's noise is drawn from (noise seed, frame_index) alone, so a frame's
            content does not depend on how many frames were rendered before it (lockstep determinism
            whether or not a client was connected earlier).

        Returns
        -------
        ndarray of uint8, shape (H, W)
        """
        c = np.asarray(pos_enu_m, dtype=float).reshape(3)
        w, h = self.camera.width_px, self.camera.height_px
        if self.known_map is not None and bool(self.known_map.is_occupied(c.reshape(1, 3))[0]):
            return np.zeros((h, w), dtype=np.uint8)
        r_wc = camera_rotation(roll_rad, pitch_rad, yaw_enu_rad)
        img = self._draw_clean(c, r_wc)
        rng = self._rng if frame_index is None else np.random.default_rng([self._noise_seed, 104_729, frame_index])
        return self._imaging(img, exposure, rng)

    def render_clean(
        self, pos_enu_m: np.ndarray | tuple[float, float, float], roll_rad: float, pitch_rad: float,
        yaw_enu_rad: float,
    ) -> np.ndarray:
        """The frame before exposure, blur and noise, (H, W) uint8 (for tests)."""
        c = np.asarray(pos_enu_m, dtype=float).reshape(3)
        return self._draw_clean(c, camera_rotation(roll_rad, pitch_rad, yaw_enu_rad))

    def project_tag(
        self, target: Target, pos_enu_m: np.ndarray | tuple[float, float, float], roll_rad: float,
        pitch_rad: float, yaw_enu_rad: float, margin_cells: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """True image corners of a target's tag (TL, TR, BR, BL), shape (4, 2), and their depths (4,)."""
        r_wc = camera_rotation(roll_rad, pitch_rad, yaw_enu_rad)
        return project_points(tag_corners_world(target, margin_cells), np.asarray(pos_enu_m, float), r_wc,
                              self.intrinsics)

    def shows_tag(
        self, pos_enu_m: np.ndarray | tuple[float, float, float], roll_rad: float, pitch_rad: float,
        yaw_enu_rad: float,
    ) -> bool:
        """False only when no target's tag changes a pixel of the frame :meth:`render` draws from this pose.

        The test is the one the drawing itself makes (:meth:`_tag_roi`): a tag is composited into the bounding
        box of its projected corners, white margin included, grown by one pixel; when that box is empty for every
        target the frame is the floor, walls and boxes alone, with no part of any tag in it. A tag hidden under
        a box still counts as shown (conservative). The camera's position and attitude are the true ones, as for
        :meth:`render`.
        """
        c = np.asarray(pos_enu_m, dtype=float).reshape(3)
        r_wc = camera_rotation(roll_rad, pitch_rad, yaw_enu_rad)
        return any(self._tag_roi(target, c, r_wc) is not None for target in self._targets)

    def tag_in_view(
        self, target: Target, pos_enu_m: np.ndarray | tuple[float, float, float], roll_rad: float,
        pitch_rad: float, yaw_enu_rad: float, border_px: float = 2.0,
    ) -> bool:
        """True when the tag *with its white margin* is in the image and unoccluded.

        In the image: every corner at least ``border_px`` from the edges. Unoccluded (with a known
        map): the camera is in free space and rays to the tag's centre and corners reach the floor.
        """
        uv, depth = self.project_tag(target, pos_enu_m, roll_rad, pitch_rad, yaw_enu_rad, TAG_MARGIN_CELLS)
        w, h = self.camera.width_px, self.camera.height_px
        inside = bool(
            np.all(depth > NEAR_M)
            and np.all(uv >= border_px)
            and np.all(uv[:, 0] <= w - 1 - border_px)
            and np.all(uv[:, 1] <= h - 1 - border_px)
        )
        if not inside or self.known_map is None:
            return inside
        c = np.asarray(pos_enu_m, dtype=float).reshape(3)
        pts = np.vstack([tag_corners_world(target, TAG_MARGIN_CELLS), [[target.x_m, target.y_m, 0.0]]])
        d = pts - c
        dist = np.linalg.norm(d, axis=1)
        rng = self.known_map.raycast_batch(np.broadcast_to(c, d.shape), d, float(dist.max()) + 1.0)
        return bool(np.all(rng >= dist - 2.0 * self.known_map.voxel_m))

    # ------------------------------------------------------------------ drawing
    def _draw_clean(self, c: np.ndarray, r_wc: np.ndarray) -> np.ndarray:
        r_cw = r_wc.T
        t = -r_cw @ c
        h_fi = self.K @ np.column_stack([r_cw[:, 0], r_cw[:, 1], t])  # floor (x, y, 1) -> image
        img = self._draw_floor(h_fi, c)
        for target in self._targets:
            self._draw_tag(img, target, h_fi, c, r_wc)
        self._draw_solids(img, c, r_wc)
        return img

    def _draw_floor(self, h_fi: np.ndarray, c: np.ndarray) -> np.ndarray:
        w, h = self.camera.width_px, self.camera.height_px
        footprint_m = max(c[2], 0.05) / self.intrinsics.fx_px  # ground size of a pixel at nadir
        level = int(np.clip(round(math.log2(max(footprint_m / self.texel_m, 1e-6))), 0, len(self._levels) - 1))
        tau = self.texel_m * 2**level
        hall = self.scenario.hall
        # texel (i, j) of this level -> floor point (x, y): x = x_min + (i + 1/2) tau, y likewise
        a = np.array([[tau, 0.0, hall.x_min_m + 0.5 * tau], [0.0, tau, hall.y_min_m + 0.5 * tau], [0, 0, 1]])
        return cv2.warpPerspective(self._levels[level], h_fi @ a, (w, h), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=60)

    def _tag_roi(self, target: Target, c: np.ndarray, r_wc: np.ndarray) -> tuple[int, int, int, int] | None:
        """The image rectangle ``(x0, y0, x1, y1)`` (end exclusive) :meth:`_draw_tag` composites a target's tag
        into: the bounding box of its projected corners (with the white margin) grown by a pixel, clipped to the
        image; None when it draws nothing (a corner behind the near plane, or the box wholly beyond the image)."""
        w, h = self.camera.width_px, self.camera.height_px
        uv, depth = project_points(tag_corners_world(target, TAG_MARGIN_CELLS), c, r_wc, self.intrinsics)
        if np.any(depth < NEAR_M):
            return None
        x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 1
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 2
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 <= x0 or y1 <= y0:
            return None
        return int(x0), int(y0), int(x1), int(y1)

    def _draw_tag(self, img: np.ndarray, target: Target, h_fi: np.ndarray, c: np.ndarray, r_wc: np.ndarray) -> None:
        roi = self._tag_roi(target, c, r_wc)
        if roi is None:
            return
        x0, y0, x1, y1 = roi
        tex = tag_texture(target.tag_id)
        n = tex.shape[0]
        side_m = target.tag_size_m * (8 + 2 * TAG_MARGIN_CELLS) / 8.0
        e = side_m / n
        # tag texel (u, v) -> floor point: x = x_t - S/2 + (u + 1/2) e,  y = y_t + S/2 - (v + 1/2) e
        a = np.array([[e, 0.0, target.x_m - side_m / 2 + 0.5 * e], [0.0, -e, target.y_m + side_m / 2 - 0.5 * e],
                      [0.0, 0.0, 1.0]])
        s = int(self.camera.tag_supersample)
        # ROI image pixel (x, y) -> hi-res pixel: X = s (x - x0 + 1/2) - 1/2
        sup = np.array([[s, 0.0, s * (0.5 - x0) - 0.5], [0.0, s, s * (0.5 - y0) - 0.5], [0.0, 0.0, 1.0]])
        m = sup @ h_fi @ a
        size = (s * (x1 - x0), s * (y1 - y0))
        hi = cv2.warpPerspective(tex, m, size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        alpha_hi = cv2.warpPerspective(np.full_like(tex, 255), m, size, flags=cv2.INTER_NEAREST,
                                       borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        lo = cv2.resize(hi, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA).astype(np.uint16)
        alpha = cv2.resize(alpha_hi, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA).astype(np.uint16)
        # hi was 0 outside the tag, so lo is already premultiplied by alpha: out = lo + (1 - a) roi
        under = img[y0:y1, x0:x1].astype(np.uint16)
        img[y0:y1, x0:x1] = np.clip(lo + (under * (255 - alpha) + 127) // 255, 0, 255).astype(np.uint8)

    def _draw_solids(self, img: np.ndarray, c: np.ndarray, r_wc: np.ndarray) -> None:
        w, h = self.camera.width_px, self.camera.height_px
        if not self.cull:
            for poly, shade in self._shell:
                self._fill_face(img, poly, shade, c, r_wc)
        order = self._box_order(c, r_wc, w, h)
        if not self.cull:
            for b in order:
                self._draw_box(img, b, c, r_wc)
            return
        # the faces _draw_box would draw, in its order (shell first, then per box: x side, y side, top or bottom)
        b = np.asarray(order, dtype=np.intp)
        lo, hi = self._box_min[b], self._box_max[b]
        pick = np.full((b.size, 3), -1, dtype=np.intp)
        for axis in range(3):
            pick[:, axis] = np.where(c[axis] < lo[:, axis], 2 * axis, np.where(c[axis] > hi[:, axis], 2 * axis + 1, -1))
        rows, cols = np.nonzero(pick >= 0)
        fb, ff = b[rows], pick[rows, cols]
        polys = np.concatenate([self._shell_faces, self._box_faces[fb, ff]])
        shades = np.concatenate([self._shell_shade, self._box_face_shade[fb, ff]])
        for i in np.flatnonzero(may_reach_image(polys, c, r_wc, self.K, w, h)):
            self._fill_face(img, polys[i], shades[i], c, r_wc)

    def _box_order(self, c: np.ndarray, r_wc: np.ndarray, w: int, h: int) -> np.ndarray:
        """The boxes to draw, farthest first; with :attr:`cull`, only those with a corner in front of the camera
        and not all beyond one edge of the image (unculled: every box)."""
        if self._box_corners.shape[0] == 0:
            return np.zeros(0, dtype=np.intp)
        if self.cull:
            uv, depth = project_points(self._box_corners.reshape(-1, 3), c, r_wc, self.intrinsics)
            uv = uv.reshape(-1, 8, 2)
            depth = depth.reshape(-1, 8)
            front = depth > NEAR_M
            all_front = front.all(axis=1)
            off = (
                (uv[..., 0] < 0).all(axis=1) | (uv[..., 0] > w).all(axis=1)
                | (uv[..., 1] < 0).all(axis=1) | (uv[..., 1] > h).all(axis=1)
            )
            idx = np.flatnonzero(front.any(axis=1) & ~(all_front & off))
        else:
            idx = np.arange(self._box_corners.shape[0])
        lo, hi = self._box_min[idx], self._box_max[idx]
        gap = np.maximum(np.maximum(lo[:, :2] - c[:2], 0.0), c[:2] - hi[:, :2])
        return idx[np.argsort(-np.hypot(gap[:, 0], gap[:, 1]), kind="stable")]

    def _draw_box(self, img: np.ndarray, b: int, c: np.ndarray, r_wc: np.ndarray) -> None:
        (x0, y0, z0), (x1, y1, z1) = self._box_min[b], self._box_max[b]
        top, side_x, side_y, bottom = self._box_shade[b]
        faces = []
        if c[0] < x0:
            faces.append((np.array([[x0, y0, z0], [x0, y1, z0], [x0, y1, z1], [x0, y0, z1]]), side_x))
        elif c[0] > x1:
            faces.append((np.array([[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]]), side_x))
        if c[1] < y0:
            faces.append((np.array([[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]]), side_y))
        elif c[1] > y1:
            faces.append((np.array([[x0, y1, z0], [x1, y1, z0], [x1, y1, z1], [x0, y1, z1]]), side_y))
        if c[2] > z1:
            faces.append((np.array([[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]]), top))
        elif c[2] < z0:
            faces.append((np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0]]), bottom))
        for poly, shade in faces:
            self._fill_face(img, poly, shade, c, r_wc)

    def _fill_face(self, img: np.ndarray, poly_w: np.ndarray, shade: float, c: np.ndarray, r_wc: np.ndarray) -> None:
        poly_c = clip_near((poly_w - c) @ r_wc, NEAR_M)
        if poly_c.shape[0] < 3:
            return
        k = self.K
        u = k[0, 0] * poly_c[:, 0] / poly_c[:, 2] + k[0, 2]
        v = k[1, 1] * poly_c[:, 1] / poly_c[:, 2] + k[1, 2]
        w, h = self.camera.width_px, self.camera.height_px
        if u.max() < 0 or u.min() > w or v.max() < 0 or v.min() > h:
            return
        pts = np.rint(np.clip(np.column_stack([u, v]), -1e6, 1e6) * 16).astype(np.int32)
        cv2.fillConvexPoly(img, pts, round(float(shade)), lineType=cv2.LINE_AA, shift=4)

    # ------------------------------------------------------------------ imaging
    def _imaging(self, img: np.ndarray, exposure: float, rng: np.random.Generator) -> np.ndarray:
        cam = self.camera
        if exposure != 1.0:
            img = cv2.convertScaleAbs(img, alpha=float(exposure))
        if cam.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), cam.blur_sigma_px)
        if self._noise is not None:
            k = int(rng.integers(_NOISE_BANK))
            oy, ox = (int(v) for v in rng.integers(0, _NOISE_PAD, size=2))
            window = (k, slice(oy, oy + cam.height_px), slice(ox, ox + cam.width_px))
            up, down = self._noise
            img = cv2.subtract(cv2.add(img, up[window]), down[window])
        return img


def random_pose_seeing(
    renderer: CameraRenderer, target: Target, height_m: float, rng: np.random.Generator,
    max_tilt_rad: float = math.radians(15.0), tries: int = 2000,
) -> Pose:
    """A random pose at ``height_m`` that sees a target's whole tag (with its margin), unoccluded.

    Roll and pitch uniform with ``hypot(roll, pitch) <= max_tilt_rad``, yaw uniform, (x, y) uniform
    within ``0.6 h + 0.3`` m of the tag; rejection-sampled with :meth:`CameraRenderer.tag_in_view`.
    For tests and benchmarks.

    Raises
    ------
    RuntimeError
        When no such pose is found in ``tries`` draws.
    """
    reach = 0.6 * height_m + 0.3
    for _ in range(tries):
        roll, pitch = rng.uniform(-max_tilt_rad, max_tilt_rad, size=2)
        if math.hypot(roll, pitch) > max_tilt_rad:
            continue
        x, y = target.x_m + rng.uniform(-reach, reach), target.y_m + rng.uniform(-reach, reach)
        yaw = float(rng.uniform(-math.pi, math.pi))
        pose = Pose(float(x), float(y), float(height_m), float(roll), float(pitch), yaw)
        if renderer.tag_in_view(target, pose.position_m, pose.roll_rad, pose.pitch_rad, pose.yaw_rad):
            return pose
    raise RuntimeError(f"no pose at {height_m} m sees tag {target.tag_id} in {tries} draws")
