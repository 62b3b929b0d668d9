"""AprilTag 36h11 detection with OpenCV's ``cv2.aruco`` (``ArucoDetector``, OpenCV >= 4.7).

Settings (measured in ``shared/VISION.md``): the default contour candidate finder with
``CORNER_REFINE_SUBPIX`` (0.2-0.5 px corners, 6-7 ms at 640x480). Not ``CORNER_REFINE_APRILTAG``:
despite its name it swaps in apriltag2's quad finder, 8-10x slower, less robust to blur, with a
+0.5 px corner offset. ``errorCorrectionRate`` stays at the default 0.6 (no false positives seen);
``minMarkerDistanceRate`` is lowered from 0.125 to 0.05 (measured here): at 0.125 the outline of the
tag's white margin (2 cells out, mean corner distance 2.8 cells = 0.09 of the square's perimeter)
is grouped with the black square as "the same candidate", and when the margin comes near the
image edge the group is dropped whole, losing ~1.5 % of fully-visible tags at 1-4 m. Only the
expected ids are accepted, and a quad whose shortest side is under ``min_side_px`` (too
small to decode reliably) or that is not convex is rejected.

Corners come in OpenCV's marker order TL, TR, BR, BL (clockwise in the image) and OpenCV's pixel
convention (integer = pixel centre). The centre is the intersection of the diagonals, which, unlike
the corner mean, is the projection of the tag's centre under perspective::

    l1 = p0 x p2,   l2 = p1 x p3,   c ~ l1 x l2      (homogeneous points and lines)
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["TagDetection", "TagDetector", "quad_center"]


@dataclass(frozen=True)
class TagDetection:
    """One detected tag.

    Attributes
    ----------
    tag_id : int
    corners_px : ndarray of float, shape (4, 2)
        TL, TR, BR, BL of the black square, pixels.
    center_px : ndarray of float, shape (2,)
        Intersection of the diagonals, pixels.
    """

    tag_id: int
    corners_px: np.ndarray
    center_px: np.ndarray

    @property
    def min_side_px(self) -> float:
        """Shortest side of the quad, pixels."""
        return float(np.min(np.linalg.norm(self.corners_px - np.roll(self.corners_px, -1, axis=0), axis=1)))


def quad_center(corners_px: np.ndarray) -> np.ndarray:
    """Intersection of the diagonals p0-p2 and p1-p3 of a quad (4, 2) -> (2,)."""
    p = np.column_stack([np.asarray(corners_px, float).reshape(4, 2), np.ones(4)])
    c = np.cross(np.cross(p[0], p[2]), np.cross(p[1], p[3]))
    if abs(c[2]) < 1e-12:
        return p[:, :2].mean(axis=0)
    return c[:2] / c[2]


def _convex(corners_px: np.ndarray) -> bool:
    """True when the quad is strictly convex with a consistent winding."""
    d = np.roll(corners_px, -1, axis=0) - corners_px
    z = d[:, 0] * np.roll(d, -1, axis=0)[:, 1] - d[:, 1] * np.roll(d, -1, axis=0)[:, 0]
    return bool(np.all(z > 0) or np.all(z < 0))


class TagDetector:
    """Detects the expected AprilTag 36h11 ids in grey frames.

    Parameters
    ----------
    tag_ids : iterable of int
        The ids to accept (e.g. the scenario's targets); every other id is ignored and counted.
    corner_refine_win_px : int
        ``cornerRefinementWinSize``: keep it under about one tag cell in pixels at the highest
        altitude (a 0.3 m tag at 4 m is ~4.3 px per cell at 640 px, 70 deg).
    error_correction_rate : float
        ``errorCorrectionRate`` of the dictionary decoding (0.6 default; lower = stricter).
    min_marker_distance_rate : float
        ``minMarkerDistanceRate`` (see the module docstring).
    min_side_px : float
        Reject quads whose shortest side is shorter (decoding below ~15 px is unreliable).
    n_threads : int or None
        If given, ``cv2.setNumThreads`` (pin it on a board so the detector does not fight the
        flight stack). None leaves OpenCV's setting alone.

    Attributes
    ----------
    unexpected : int
        Decoded tags whose id is not in ``tag_ids`` (ignored).
    """

    def __init__(self, tag_ids: Iterable[int], corner_refine_win_px: int = 5, error_correction_rate: float = 0.6,
                 min_marker_distance_rate: float = 0.05, min_side_px: float = 12.0,
                 n_threads: int | None = None) -> None:
        self.tag_ids = frozenset(int(i) for i in tag_ids)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        params.cornerRefinementWinSize = int(corner_refine_win_px)
        params.errorCorrectionRate = float(error_correction_rate)
        params.minMarkerDistanceRate = float(min_marker_distance_rate)
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
        self._detector = cv2.aruco.ArucoDetector(dictionary, params)
        self.min_side_px = float(min_side_px)
        if n_threads is not None:
            cv2.setNumThreads(int(n_threads))
        self.unexpected = 0

    def detect(self, image: np.ndarray) -> list[TagDetection]:
        """Expected tags in a frame.

        A frame of one grey level (no contrast: no tag; the simulated camera's frame where no tag can show) is
        answered without running the detector, which would find nothing in it either.

        Parameters
        ----------
        image : ndarray of uint8, shape (H, W) (or (H, W, 3) BGR)

        Returns
        -------
        list of TagDetection
            At most one per id (the largest quad if an id is seen twice), sorted by id.
        """
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if gray.min() == gray.max():
            return []
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return []
        best: dict[int, TagDetection] = {}
        for quad, tid in zip(corners, ids.ravel(), strict=True):
            tag_id = int(tid)
            if tag_id not in self.tag_ids:
                self.unexpected += 1
                continue
            pts = np.asarray(quad, dtype=float).reshape(4, 2)
            det = TagDetection(tag_id, pts, quad_center(pts))
            if det.min_side_px < self.min_side_px or not _convex(pts):
                continue
            if tag_id not in best or det.min_side_px > best[tag_id].min_side_px:
                best[tag_id] = det
        return [best[k] for k in sorted(best)]
