"""The harness's downward-camera renderer."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.vision import TagDetector, camera_rotation, project_points
from companion.world import KnownMap, Scenario, Target
from sitl_harness.camera import TAG_MARGIN_CELLS, CameraModel, CameraRenderer, random_pose_seeing


def test_shape_dtype_and_determinism(tall_one: Scenario, tall_map: KnownMap) -> None:
    a = CameraRenderer(tall_one, tall_map, seed=5)
    b = CameraRenderer(tall_one, tall_map, seed=5)
    c = CameraRenderer(tall_one, tall_map, seed=6)
    pose = ((0.0, 0.0, 1.5), 0.05, -0.02, 0.4)
    fa, fb, fc = a.render(*pose), b.render(*pose), c.render(*pose)
    assert fa.shape == (480, 640) and fa.dtype == np.uint8
    assert np.array_equal(fa, fb)
    assert not np.array_equal(fa, fc)
    # UAVs of one mission: same world (seed), own noise (noise_seed)
    other_uav = CameraRenderer(tall_one, tall_map, seed=5, noise_seed=99)
    assert np.array_equal(a.render_clean(*pose), other_uav.render_clean(*pose))
    assert not np.array_equal(a.render(*pose), other_uav.render(*pose))
    small = CameraRenderer(tall_one, tall_map, CameraModel(width_px=320, height_px=240, hfov_deg=60), seed=5)
    assert small.render(*pose).shape == (240, 320)


def test_exposure_blur_and_noise(tall_one: Scenario, tall_map: KnownMap) -> None:
    r = CameraRenderer(tall_one, tall_map, CameraModel(blur_sigma_px=0.0, noise_sigma=0.0), seed=1)
    noisy = CameraRenderer(tall_one, tall_map, CameraModel(blur_sigma_px=0.0, noise_sigma=6.0), seed=1)
    pose = ((0.5, 0.5, 2.0), 0.0, 0.0, 0.0)
    base = r.render(*pose)
    assert np.array_equal(base, r.render_clean(*pose))
    bright = r.render(*pose, exposure=1.5)
    assert bright.mean() > 1.3 * base.mean()
    diff = noisy.render(*pose).astype(float) - base
    assert 4.5 < diff.std() < 7.5 and abs(diff.mean()) < 1.0


def test_camera_inside_an_obstacle_sees_black(renderer: CameraRenderer, tall_one: Scenario) -> None:
    pillar = next(b for b in tall_one.boxes if "pillar" in b.name)
    centre = [(pillar.min_m[k] + pillar.max_m[k]) / 2 for k in range(3)]
    assert renderer.render(centre, 0.0, 0.0, 0.0).max() == 0


@pytest.mark.parametrize("height_m", [1.0, 2.5])
def test_tag_appears_where_projected(clean_renderer: CameraRenderer, tall_one: Scenario, height_m: float) -> None:
    tag = tall_one.targets["P1"]
    c = np.array([tag.x_m - 0.15, tag.y_m + 0.1, height_m])
    roll, pitch, yaw = 0.08, -0.05, 0.9
    img = clean_renderer.render_clean(c, roll, pitch, yaw).astype(int)
    r_wc = camera_rotation(roll, pitch, yaw)
    cell = tag.tag_size_m / 8
    half = tag.tag_size_m / 2
    # the middle of the black border ring (half a cell inside the black square's edge) is black,
    # the middle of the white margin (one cell outside it) is white
    border = [(tag.x_m + s * (half - cell / 2), tag.y_m + t * half * 0.8) for s in (-1, 1) for t in (-1, 0, 1)]
    margin = [(tag.x_m + s * (half + cell * TAG_MARGIN_CELLS / 2), tag.y_m + t * half) for s in (-1, 1)
              for t in (-1, 0, 1)]
    for pts, lo, hi in ((border, 0, 60), (margin, 200, 255)):
        uv, depth = project_points(np.array([[x, y, 0.0] for x, y in pts]), c, r_wc, clean_renderer.intrinsics)
        assert np.all(depth > 0)
        vals = img[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)]
        assert np.all((vals >= lo) & (vals <= hi)), vals


def test_detected_corners_match_projection(renderer: CameraRenderer, tall_one: Scenario) -> None:
    tag = tall_one.targets["P2"]
    det = TagDetector({tag.tag_id})
    pose = ((tag.x_m + 0.3, tag.y_m - 0.2, 2.0), -0.06, 0.04, -0.5)
    found = det.detect(renderer.render(*pose))
    assert [d.tag_id for d in found] == [tag.tag_id]
    truth, _ = renderer.project_tag(tag, *pose)
    assert np.sqrt(np.mean(np.sum((found[0].corners_px - truth) ** 2, axis=1))) < 0.6


def test_obstacle_top_hides_the_floor_and_the_tag(tall_one: Scenario) -> None:
    sofa = next(b for b in tall_one.boxes if b.name == "w_sofa")
    cx, cy = (sofa.min_m[0] + sofa.max_m[0]) / 2, (sofa.min_m[1] + sofa.max_m[1]) / 2
    hidden = dataclasses.replace(tall_one, targets={"T": Target("T", cx, cy, 7)})
    bare = dataclasses.replace(hidden, boxes=())
    model = CameraModel(blur_sigma_px=0.0, noise_sigma=0.0)
    pose = ((cx + 0.1, cy - 0.1, 2.2), 0.0, 0.0, 0.0)
    det = TagDetector({7})
    assert [d.tag_id for d in det.detect(CameraRenderer(bare, None, model, seed=2).render(*pose))] == [7]
    r = CameraRenderer(hidden, KnownMap(hidden), model, seed=2)
    img = r.render(*pose)
    assert det.detect(img) == []
    # the projected sofa top (shrunk a little) is one flat shade; the bare floor there is textured
    r_wc = camera_rotation(0.0, 0.0, 0.0)
    top = sofa.max_m[2]
    inner = np.array([[cx + sx * 0.8, cy + sy * 0.3, top] for sx in (-1, 1) for sy in (-1, 1)])
    uv, _ = project_points(inner, np.array(pose[0]), r_wc, r.intrinsics)
    (u0, v0), (u1, v1) = np.floor(uv.min(axis=0)).astype(int), np.ceil(uv.max(axis=0)).astype(int)
    patch = img[v0:v1, u0:u1]
    assert patch.size > 2000 and patch.std() == 0.0
    assert CameraRenderer(bare, None, model, seed=2).render(*pose)[v0:v1, u0:u1].std() > 2.0


def test_wall_side_hides_the_floor_behind(clean_renderer: CameraRenderer, tall_one: Scenario) -> None:
    # 0.5 m south of the 3 m east-west partition (y = 4.9 .. 5.1), 2 m up, nose up: looking at it
    c = np.array([5.0, 4.4, 2.0])
    roll, pitch, yaw = 0.0, 0.3, math.pi / 2
    img = clean_renderer.render_clean(c, roll, pitch, yaw)
    r_wc = camera_rotation(roll, pitch, yaw)
    behind = np.array([[x, y, 0.0] for x in (4.6, 5.0, 5.4) for y in (5.4, 5.8)])
    uv, depth = project_points(behind, c, r_wc, clean_renderer.intrinsics)
    assert np.all(depth > 0) and np.all((uv >= 0).all(axis=1) & (uv[:, 0] < 640) & (uv[:, 1] < 480))
    vals = img[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)]
    assert len(set(vals.tolist())) == 1  # one flat wall face, not the textured floor


def test_shows_tag_is_false_only_for_frames_without_any_tag_pixel(tall_one: Scenario, tall_map: KnownMap) -> None:
    """Where ``shows_tag`` is False the frame is pixel for pixel the one drawn with no target at all (what the
    harness's ``camera_frames = 'tags'`` relies on), and it is True wherever the tag can be detected."""
    r = CameraRenderer(tall_one, tall_map, seed=3)
    bare = CameraRenderer(dataclasses.replace(tall_one, targets={}), tall_map, seed=3)
    detector = TagDetector([t.tag_id for t in tall_one.targets.values()])
    tag = tall_one.targets["P1"]
    rng = np.random.default_rng(11)
    shown = hidden = 0
    for i in range(120):
        c = (tag.x_m + rng.uniform(-3.0, 3.0), tag.y_m + rng.uniform(-3.0, 3.0), rng.uniform(0.5, 3.5))
        roll, pitch, yaw = rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25), rng.uniform(-math.pi, math.pi)
        frame = r.render(c, roll, pitch, yaw, frame_index=i)
        if r.shows_tag(c, roll, pitch, yaw):
            shown += 1
            continue
        hidden += 1
        assert np.array_equal(frame, bare.render(c, roll, pitch, yaw, frame_index=i))
        assert detector.detect(frame) == []
    for _ in range(20):  # every pose that sees the whole tag shows it
        pose = random_pose_seeing(r, tag, rng.uniform(1.0, 3.0), rng)
        assert r.shows_tag(pose.position_m, pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
    assert shown > 10 and hidden > 10
