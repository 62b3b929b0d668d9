"""Camera mount and pinhole conventions."""

from __future__ import annotations

import math

import numpy as np

from companion.vision import CameraIntrinsics, camera_rotation, pixel_rays_world, project_points, rot_world_body

INTR = CameraIntrinsics.from_hfov(640, 480, 70.0)


def test_intrinsics_from_hfov() -> None:
    assert math.isclose(INTR.fx_px, 320.0 / math.tan(math.radians(35.0)))
    assert (INTR.cx_px, INTR.cy_px) == (319.5, 239.5)
    assert np.allclose(INTR.K @ INTR.K_inv, np.eye(3))


def test_body_axes_in_world() -> None:
    # facing east, level: forward = +x, right = -y (south), down = -z
    r = rot_world_body(0.0, 0.0, 0.0)
    assert np.allclose(r @ [1, 0, 0], [1, 0, 0])
    assert np.allclose(r @ [0, 1, 0], [0, -1, 0])
    assert np.allclose(r @ [0, 0, 1], [0, 0, -1])
    # facing north: forward = +y
    assert np.allclose(rot_world_body(0.0, 0.0, math.pi / 2) @ [1, 0, 0], [0, 1, 0])


def test_camera_axis_tilts_with_roll_and_pitch() -> None:
    # right side down (roll > 0) while facing east: the belly and the camera look north (left)
    axis = camera_rotation(0.2, 0.0, 0.0)[:, 2]
    assert axis[1] > 0.19 and axis[2] < 0
    # nose up (pitch > 0): the belly swings forward, the camera looks ahead (east when facing east);
    # a quad accelerating forward pitches nose down and looks behind
    axis = camera_rotation(0.0, 0.2, 0.0)[:, 2]
    assert axis[0] > 0.19 and axis[2] < 0
    assert camera_rotation(0.0, -0.2, 0.0)[0, 2] < -0.19


def test_image_top_is_forward_and_right_is_right() -> None:
    r_wc = camera_rotation(0.0, 0.0, math.pi / 2)  # facing north at 2 m
    c = np.array([0.0, 0.0, 2.0])
    uv, depth = project_points(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), c, r_wc, INTR)
    assert depth[0] > 0 and uv[0, 1] < INTR.cy_px - 100  # a point ahead is near the top
    assert uv[1, 0] > INTR.cx_px + 100  # a point to the right (east) is on the right


def test_projection_and_rays_are_inverse() -> None:
    rng = np.random.default_rng(0)
    r_wc = camera_rotation(0.1, -0.2, 1.0)
    c = np.array([1.0, 2.0, 2.5])
    uv = rng.uniform([0, 0], [639, 479], size=(50, 2))
    d = pixel_rays_world(uv, r_wc, INTR)
    p = c + d * rng.uniform(0.5, 3.0, size=(50, 1))
    uv2, depth = project_points(p, c, r_wc, INTR)
    assert np.all(depth > 0)
    assert np.allclose(uv, uv2, atol=1e-9)
