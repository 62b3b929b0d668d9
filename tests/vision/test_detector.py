"""AprilTag detection on rendered frames, and the tag's world position."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.vision import Pose, TagDetection, TagDetector, floor_intersection, quad_center, tag_world_position
from companion.world import Scenario
from sitl_harness.camera import CameraRenderer
from tests.vision.helpers import pose_seeing, render


def test_quad_center_is_the_diagonal_intersection() -> None:
    sq = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    assert np.allclose(quad_center(sq), [1.0, 1.0])
    trap = np.array([[0.0, 0.0], [4.0, 0.0], [3.0, 2.0], [1.0, 2.0]])  # perspective-like: not the mean
    c = quad_center(trap)
    assert np.isclose(c[0], 2.0) and c[1] > 1.0


@pytest.mark.parametrize("height_m", [1.0, 2.0, 3.0, 4.0])
def test_detects_the_rendered_tag_and_locates_it(renderer: CameraRenderer, tall_one: Scenario,
                                                 height_m: float) -> None:
    rng = np.random.default_rng(int(height_m * 10))
    tag = tall_one.targets["P1"]
    det = TagDetector({t.tag_id for t in tall_one.targets.values()})
    for _ in range(4):
        pose = pose_seeing(renderer, tag, height_m, rng)
        found = det.detect(render(renderer, pose, exposure=rng.uniform(0.8, 1.2)))
        assert [d.tag_id for d in found] == [tag.tag_id], pose
        truth, _ = renderer.project_tag(tag, pose.position_m, pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
        assert np.linalg.norm(found[0].center_px - quad_center(truth)) < 1.0  # RMS 0.06 (1 m) .. 0.3 px (4 m)
        fix = tag_world_position(found[0], pose, renderer.intrinsics)
        assert fix is not None and fix.tag_id == tag.tag_id
        assert np.hypot(*(fix.xy_m - [tag.x_m, tag.y_m])) < 0.05  # brief: 0.1 m with the exact pose
        assert fix.range_m == pytest.approx(np.linalg.norm(pose.position_m - [tag.x_m, tag.y_m, 0.0]), abs=0.05)


def test_rejects_unexpected_ids(renderer: CameraRenderer, tall_one: Scenario) -> None:
    tag = tall_one.targets["P1"]
    pose = pose_seeing(renderer, tag, 2.0, np.random.default_rng(1))
    img = render(renderer, pose)
    other = TagDetector({tag.tag_id + 1, 300})
    assert other.detect(img) == [] and other.unexpected == 1
    assert [d.tag_id for d in TagDetector({tag.tag_id}).detect(img)] == [tag.tag_id]


def test_no_tag_no_detection(renderer: CameraRenderer) -> None:
    det = TagDetector(range(587))
    rng = np.random.default_rng(2)
    for _ in range(10):
        pose = Pose(rng.uniform(-1, 1), rng.uniform(-1.5, 0.5), rng.uniform(1.0, 2.5), 0.1, -0.1, rng.uniform(-3, 3))
        assert det.detect(render(renderer, pose)) == []


def test_a_frame_of_one_grey_level_has_no_tag_and_a_faint_tag_is_still_seen(renderer: CameraRenderer,
                                                                             tall_one: Scenario) -> None:
    """The harness's frame where no tag can show is one grey level; the detector's shortcut for such a frame must
    not cost a tag seen at low contrast (a quarter of the rendered frame's)."""
    tag = tall_one.targets["P1"]
    det = TagDetector({tag.tag_id})
    img = render(renderer, pose_seeing(renderer, tag, 2.0, np.random.default_rng(4)))
    assert det.detect(np.full_like(img, 128)) == []
    faint = (img // 4 + 96).astype(np.uint8)
    assert int(faint.max()) - int(faint.min()) <= 64
    assert [d.tag_id for d in det.detect(faint)] == [tag.tag_id]


# ------------------------------------------------------------------ world position and covariance


def _detection_at(u: float, v: float) -> TagDetection:
    c = np.array([u, v])
    return TagDetection(1, c + np.array([[-10, -10], [10, -10], [10, 10], [-10, 10]]), c)


def test_covariance_grows_with_pose_uncertainty(renderer: CameraRenderer) -> None:
    intr = renderer.intrinsics
    pose = Pose(1.0, 2.0, 2.0, 0.05, -0.04, 0.3)
    d = _detection_at(450.0, 300.0)
    small = tag_world_position(d, pose, intr, np.diag([0.01**2, 0.01**2, math.radians(1) ** 2]))
    large = tag_world_position(d, pose, intr, np.diag([0.2**2, 0.2**2, math.radians(5) ** 2]))
    exact = tag_world_position(d, pose, intr, None, sigma_z_m=0.0, sigma_tilt_rad=0.0, sigma_px=0.0)
    assert small is not None and large is not None and exact is not None
    assert np.allclose(small.xy_m, large.xy_m) and np.allclose(exact.cov_xy_m2, 0.0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(large.cov_xy_m2 - small.cov_xy_m2) > 0)  # larger in every direction
    assert large.sigma_m > 0.2 > small.sigma_m
    # more altitude noise -> more covariance off-nadir
    hi_z = tag_world_position(d, pose, intr, np.diag([0.01**2, 0.01**2, math.radians(1) ** 2]), sigma_z_m=0.2)
    assert hi_z is not None and np.trace(hi_z.cov_xy_m2) > np.trace(small.cov_xy_m2)


def test_covariance_matches_monte_carlo(renderer: CameraRenderer) -> None:
    intr = renderer.intrinsics
    pose = Pose(0.0, 0.0, 2.5, 0.1, 0.05, 1.0)
    d = _detection_at(520.0, 120.0)
    cov3 = np.array([[0.01, 0.004, 0.0], [0.004, 0.02, 0.001], [0.0, 0.001, math.radians(3) ** 2]])
    fix = tag_world_position(d, pose, intr, cov3, sigma_z_m=0.03, sigma_tilt_rad=math.radians(1), sigma_px=1.0)
    assert fix is not None
    rng = np.random.default_rng(0)
    cov_q = np.zeros((8, 8))
    cov_q[np.ix_([0, 1, 5], [0, 1, 5])] = cov3
    cov_q[2, 2], cov_q[3, 3], cov_q[4, 4] = 0.03**2, math.radians(1) ** 2, math.radians(1) ** 2
    cov_q[6, 6] = cov_q[7, 7] = 1.0
    q0 = np.concatenate([pose.as_array(), d.center_px])
    samples = rng.multivariate_normal(q0, cov_q, size=4000)
    pts = np.array([floor_intersection(q, intr) for q in samples])
    emp = np.cov(pts.T)
    assert np.allclose(np.mean(pts, axis=0), fix.xy_m, atol=0.01)
    assert np.allclose(emp, fix.cov_xy_m2, rtol=0.12, atol=2e-4)


def test_nadir_attitude_term(renderer: CameraRenderer) -> None:
    # straight below, only attitude noise: sigma_xy ~ h sigma_att
    intr = renderer.intrinsics
    h, s = 3.0, math.radians(2.0)
    fix = tag_world_position(_detection_at(intr.cx_px, intr.cy_px), Pose(0.0, 0.0, h), intr, None,
                             sigma_z_m=0.0, sigma_tilt_rad=s, sigma_px=0.0)
    assert fix is not None and fix.off_nadir_rad == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(np.sqrt(np.diag(fix.cov_xy_m2)), h * s, rtol=1e-3)


def test_ray_above_the_horizon_gives_none(renderer: CameraRenderer) -> None:
    assert tag_world_position(_detection_at(320, 240), Pose(0.0, 0.0, 2.0, math.radians(100)), renderer.intrinsics) \
        is None
    assert tag_world_position(_detection_at(320, 240), Pose(0.0, 0.0, -0.1), renderer.intrinsics) is None


def test_tag_whose_margin_nearly_touches_the_image_edge(renderer: CameraRenderer, tall_one: Scenario) -> None:
    # regression: with OpenCV's default minMarkerDistanceRate (0.125) these were lost (see detector.py)
    tag = tall_one.targets["P1"]
    det = TagDetector({tag.tag_id})
    rng = np.random.default_rng(11)
    near_edge = 0
    for _ in range(400):
        pose = pose_seeing(renderer, tag, float(rng.choice([1.0, 2.0, 4.0])), rng)
        uv, _ = renderer.project_tag(tag, pose.position_m, pose.roll_rad, pose.pitch_rad, pose.yaw_rad, 2)
        gap = min(uv.min(), 639 - uv[:, 0].max(), 479 - uv[:, 1].max())
        if gap > 12:
            continue
        near_edge += 1
        assert [d.tag_id for d in det.detect(render(renderer, pose))] == [tag.tag_id], pose
        if near_edge == 12:
            break
    assert near_edge == 12
