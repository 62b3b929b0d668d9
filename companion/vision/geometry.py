"""Camera geometry shared by the companion's vision and the harness's camera renderer.

Frames
------
* World: ENU, metres, z = 0 on the floor (see :mod:`companion.world`).
* Body: FRD (x forward, y right, z down), attitude as PX4 reports it: ZYX Euler angles
  ``roll`` (positive = right side down), ``pitch`` (positive = nose up) and a yaw. The yaw handed
  around in this project is the *ENU* yaw ``psi_enu`` (counter-clockwise from +x / east); the NED
  yaw of the Euler sequence is ``psi_ned = pi/2 - psi_enu``::

      R_wb = T_enu_ned . Rz(psi_ned) . Ry(pitch) . Rx(roll),   T_enu_ned = [[0,1,0],[1,0,0],[0,0,-1]]

  ``R_wb`` maps body FRD vectors into world ENU.
* Camera: OpenCV convention (x right in the image, y down in the image, z along the optical axis).
  The camera sits at the CG looking straight down: optical axis = body +z (down), image x = body
  +y (right), image y = body -x (back), so the top of the image is the direction of flight::

      R_bc = [[0, -1, 0],      columns: camera x, y, z axes expressed in the body frame
              [1,  0, 0],
              [0,  0, 1]]
      R_wc = R_wb . R_bc

* Pixels: OpenCV convention, integer coordinates are pixel *centres*; the principal point of an
  ideal W x H camera is ((W - 1) / 2, (H - 1) / 2).

Pinhole projection of a world point P seen from a camera centre C::

    p_c = R_wc^T (P - C),   [u, v, 1]^T ~ K p_c,   K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]

and the back-projected ray of a pixel (u, v) is ``d_w = R_wc K^-1 [u, v, 1]^T``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "R_BODY_CAM",
    "CameraIntrinsics",
    "Pose",
    "camera_rotation",
    "pixel_rays_world",
    "project_points",
    "rot_world_body",
]

#: Camera axes (columns: x, y, z of the camera) in the body FRD frame (down-looking camera).
R_BODY_CAM = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
_T_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (no distortion model: frames are assumed rectified).

    Attributes
    ----------
    fx_px, fy_px : float
        Focal lengths, pixels.
    cx_px, cy_px : float
        Principal point, pixels (OpenCV convention: integer = pixel centre).
    width_px, height_px : int
        Image size, pixels.
    """

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int

    @classmethod
    def from_hfov(cls, width_px: int, height_px: int, hfov_deg: float) -> CameraIntrinsics:
        """Ideal camera with square pixels: ``fx = fy = (W / 2) / tan(hfov / 2)``, centred principal point."""
        f = 0.5 * width_px / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(f, f, (width_px - 1) / 2.0, (height_px - 1) / 2.0, int(width_px), int(height_px))

    @property
    def K(self) -> np.ndarray:
        """Camera matrix, shape (3, 3)."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def K_inv(self) -> np.ndarray:
        """Inverse camera matrix, shape (3, 3)."""
        return np.linalg.inv(self.K)


@dataclass(frozen=True)
class Pose:
    """A UAV pose: CG position in world ENU metres, attitude as roll, pitch (FRD/NED Euler) and ENU yaw.

    ``z_m`` is the height of the CG (= camera centre) above the floor.
    """

    x_m: float
    y_m: float
    z_m: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0

    @property
    def position_m(self) -> np.ndarray:
        """(x, y, z), shape (3,)."""
        return np.array([self.x_m, self.y_m, self.z_m])

    def as_array(self) -> np.ndarray:
        """(x, y, z, roll, pitch, yaw), shape (6,)."""
        return np.array([self.x_m, self.y_m, self.z_m, self.roll_rad, self.pitch_rad, self.yaw_rad])


def rot_world_body(roll_rad: float, pitch_rad: float, yaw_enu_rad: float) -> np.ndarray:
    """Rotation body FRD -> world ENU, shape (3, 3) (see the module docstring).

    R_wb = T_enu_ned . Rz(pi/2 - yaw_enu) . Ry(pitch) . Rx(roll)
    """
    psi = math.pi / 2.0 - yaw_enu_rad
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(psi), math.sin(psi)
    r_ned = np.array([
        [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
        [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
        [-sp, sr * cp, cr * cp],
    ])
    return _T_ENU_NED @ r_ned


def camera_rotation(roll_rad: float, pitch_rad: float, yaw_enu_rad: float) -> np.ndarray:
    """Rotation camera -> world ENU, ``R_wc = R_wb . R_bc``, shape (3, 3)."""
    return rot_world_body(roll_rad, pitch_rad, yaw_enu_rad) @ R_BODY_CAM


def pixel_rays_world(uv_px: np.ndarray, r_wc: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """World directions of pixel rays, ``d_w = R_wc K^-1 [u, v, 1]^T`` (not normalised).

    Parameters
    ----------
    uv_px : array_like, shape (N, 2)
        Pixel coordinates.
    r_wc : ndarray, shape (3, 3)
        Camera -> world rotation.
    intrinsics : CameraIntrinsics

    Returns
    -------
    ndarray, shape (N, 3)
        Ray directions in the world frame, camera-frame z component = 1.
    """
    uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
    d_c = np.column_stack([
        (uv[:, 0] - intrinsics.cx_px) / intrinsics.fx_px,
        (uv[:, 1] - intrinsics.cy_px) / intrinsics.fy_px,
        np.ones(uv.shape[0]),
    ])
    return d_c @ r_wc.T


def project_points(
    points_m: np.ndarray, cam_pos_m: np.ndarray, r_wc: np.ndarray, intrinsics: CameraIntrinsics
) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of world points.

    p_c = R_wc^T (P - C);  u = fx p_c,x / p_c,z + cx;  v = fy p_c,y / p_c,z + cy

    Parameters
    ----------
    points_m : array_like, shape (N, 3)
        World points, metres.
    cam_pos_m : array_like, shape (3,)
        Camera centre C, metres.
    r_wc : ndarray, shape (3, 3)
        Camera -> world rotation.
    intrinsics : CameraIntrinsics

    Returns
    -------
    uv_px : ndarray, shape (N, 2)
        Pixel coordinates (meaningless where depth <= 0).
    depth_m : ndarray, shape (N,)
        p_c,z, metres along the optical axis.
    """
    p = np.asarray(points_m, dtype=float).reshape(-1, 3) - np.asarray(cam_pos_m, dtype=float).reshape(1, 3)
    p_c = p @ r_wc
    z = p_c[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(np.abs(z) > 1e-12, 1.0 / z, 0.0)
    uv = np.column_stack([
        intrinsics.fx_px * p_c[:, 0] * inv + intrinsics.cx_px,
        intrinsics.fy_px * p_c[:, 1] * inv + intrinsics.cy_px,
    ])
    return uv, z
