"""A detected tag's world position: its centre ray intersected with the floor, with a covariance.

Ray-floor intersection (camera centre C = UAV CG, world ENU, floor plane z = z_f)::

    d_w = R_wc(roll, pitch, yaw) K^-1 [u, v, 1]^T
    lambda = (z_f - C_z) / d_w,z            (needs d_w,z < 0: the ray goes down)
    P = C + lambda d_w,    (X, Y) = P_xy

Covariance, first order: with q = (x, y, z, roll, pitch, yaw, u, v) and (X, Y) = f(q)::

    Sigma_XY = J Sigma_q J^T,   J = df/dq (2 x 8, central differences, steps 1e-4 m / 1e-5 rad / 1e-3 px)
    Sigma_q  = blockdiag(pose_cov over (x, y, yaw), sigma_z^2, sigma_tilt^2 I_2, sigma_px^2 I_2)

(rows/columns rearranged to q's order). At nadir this reduces to the familiar
``sigma_XY^2 ~ sigma_xy^2 + (h sigma_att)^2 + (h sigma_px / f)^2 + (tan(theta) sigma_h)^2``, and the
yaw term grows with the horizontal offset r of the tag from the UAV: ``(r sigma_yaw)^2`` across.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.vision.detector import TagDetection
from companion.vision.geometry import CameraIntrinsics, Pose, camera_rotation

__all__ = ["TagFix", "floor_intersection", "tag_world_position"]

_STEPS = np.array([1e-4, 1e-4, 1e-4, 1e-5, 1e-5, 1e-5, 1e-3, 1e-3])


@dataclass(frozen=True)
class TagFix:
    """A tag's estimated world position.

    Attributes
    ----------
    tag_id : int
    xy_m : ndarray, shape (2,)
        World ENU (x, y) of the tag centre, metres.
    cov_xy_m2 : ndarray, shape (2, 2)
        Its covariance, m^2.
    range_m : float
        Camera-to-tag distance along the ray, metres.
    off_nadir_rad : float
        Angle between the ray and the downward vertical.
    """

    tag_id: int
    xy_m: np.ndarray
    cov_xy_m2: np.ndarray
    range_m: float
    off_nadir_rad: float

    @property
    def sigma_m(self) -> float:
        """sqrt of the covariance's largest eigenvalue, metres."""
        return float(math.sqrt(max(np.linalg.eigvalsh(self.cov_xy_m2)[-1], 0.0)))


def floor_intersection(q: np.ndarray, intrinsics: CameraIntrinsics, floor_z_m: float = 0.0) -> np.ndarray | None:
    """Floor point (X, Y) of the pixel ray for q = (x, y, z, roll, pitch, yaw, u, v), shape (8,) -> (2,).

    Returns None when the ray does not go down (d_w,z >= 0).
    """
    x, y, z, roll, pitch, yaw, u, v = (float(a) for a in q)
    d_c = np.array([(u - intrinsics.cx_px) / intrinsics.fx_px, (v - intrinsics.cy_px) / intrinsics.fy_px, 1.0])
    d_w = camera_rotation(roll, pitch, yaw) @ d_c
    if d_w[2] >= -1e-9:
        return None
    lam = (floor_z_m - z) / d_w[2]
    return np.array([x + lam * d_w[0], y + lam * d_w[1]])


def tag_world_position(
    detection: TagDetection,
    pose: Pose,
    intrinsics: CameraIntrinsics,
    pose_cov_xy_yaw: np.ndarray | None = None,
    sigma_z_m: float = 0.02,
    sigma_tilt_rad: float = math.radians(1.0),
    sigma_px: float = 0.5,
    floor_z_m: float = 0.0,
) -> TagFix | None:
    """World position of a detected tag from the pose estimate (see the module docstring).

    Parameters
    ----------
    detection : TagDetection
    pose : Pose
        UAV pose estimate at the frame's exposure time (camera at the CG, z above the floor).
    intrinsics : CameraIntrinsics
    pose_cov_xy_yaw : ndarray, shape (3, 3), optional
        Covariance of (x, y, yaw) of the estimate, m^2 / m rad / rad^2 (None: zero).
    sigma_z_m : float
        Altitude standard deviation, metres (the downward laser).
    sigma_tilt_rad : float
        Roll and pitch standard deviation each, radians.
    sigma_px : float
        Standard deviation of the centre pixel, each axis, pixels.
    floor_z_m : float
        Height of the floor plane, metres.

    Returns
    -------
    TagFix or None
        None when the centre ray does not reach the floor (pointing at or above the horizon, or the
        camera below the floor).
    """
    q0 = np.concatenate([pose.as_array(), np.asarray(detection.center_px, float).reshape(2)])
    if q0[2] <= floor_z_m:
        return None
    p0 = floor_intersection(q0, intrinsics, floor_z_m)
    if p0 is None:
        return None
    jac = np.zeros((2, 8))
    for k in range(8):
        dq = np.zeros(8)
        dq[k] = _STEPS[k]
        fp = floor_intersection(q0 + dq, intrinsics, floor_z_m)
        fm = floor_intersection(q0 - dq, intrinsics, floor_z_m)
        if fp is None or fm is None:
            return None
        jac[:, k] = (fp - fm) / (2.0 * _STEPS[k])
    cov_q = np.zeros((8, 8))
    if pose_cov_xy_yaw is not None:
        c3 = np.asarray(pose_cov_xy_yaw, float).reshape(3, 3)
        ix = np.array([0, 1, 5])
        cov_q[np.ix_(ix, ix)] = 0.5 * (c3 + c3.T)
    cov_q[2, 2] = sigma_z_m**2
    cov_q[3, 3] = cov_q[4, 4] = sigma_tilt_rad**2
    cov_q[6, 6] = cov_q[7, 7] = sigma_px**2
    cov = jac @ cov_q @ jac.T
    c = q0[:3]
    ray = np.array([p0[0], p0[1], floor_z_m]) - c
    rng = float(np.linalg.norm(ray))
    off = float(math.acos(min(1.0, max(-1.0, -ray[2] / rng))))
    return TagFix(detection.tag_id, p0, 0.5 * (cov + cov.T), rng, off)
