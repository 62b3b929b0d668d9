"""The live view's scene (sitl_harness.scene): what each entity draws, from the scenario and the team's state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.vision.geometry import CameraIntrinsics
from companion.world import load_scenario
from sitl_harness.scene import (
    MESH_FADE_S,
    REFLEX_SHOW_S,
    Estimate,
    TeamScene,
    TruePose,
    corner_rays,
    footprint_corners,
    map_update,
    targets_update,
    uav_color,
)
from tests.conftest import SCENARIO_ONE
from tests.harness.foxglove_client import decode_message as decoded

CAMERA = CameraIntrinsics.from_hfov(640, 480, 70.0)
RAYS = corner_rays(CAMERA)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SCENARIO_ONE)


def _scene(scenario, n: int = 3) -> TeamScene:
    return TeamScene(scenario, n, CAMERA)


def test_the_map_is_one_cube_per_box_where_the_box_is_walls_apart_from_furniture(scenario) -> None:
    (entity,) = decoded(map_update(scenario.boxes)).entities
    assert entity.frame_id == "world" and len(entity.cubes) == len(scenario.boxes)
    colors = {}
    for box, cube in zip(scenario.boxes, entity.cubes, strict=True):
        for k, axis in enumerate("xyz"):
            assert getattr(cube.pose.position, axis) == pytest.approx((box.min_m[k] + box.max_m[k]) / 2)
            assert getattr(cube.size, axis) == pytest.approx(box.max_m[k] - box.min_m[k])
        colors.setdefault(box.kind, set()).add((cube.color.r, cube.color.g, cube.color.b))
    assert colors["wall"].isdisjoint(colors["sofa"]) and colors["pillar"].isdisjoint(colors["table"])
    assert colors["sofa"] == colors["table"]  # furniture is furniture


def test_each_target_is_a_tag_sized_square_on_the_floor_with_its_name(scenario) -> None:
    (entity,) = decoded(targets_update(scenario.targets)).entities
    tags = entity.cubes[1::2]
    for target, tag, text in zip(scenario.targets.values(), tags, entity.texts, strict=True):
        assert (tag.pose.position.x, tag.pose.position.y) == pytest.approx((target.x_m, target.y_m))
        assert tag.size.x == pytest.approx(target.tag_size_m) and tag.size.z < 0.01
        assert text.text.startswith(target.name)


def test_a_level_camera_sees_a_rectangle_centred_below_it_of_its_field_of_view() -> None:
    h = 1.5
    corners = footprint_corners(1.0, 2.0, h, 0.0, 0.0, 0.0, RAYS)
    assert corners.mean(axis=0) == pytest.approx((1.0, 2.0))
    # facing +x, the image's width runs across the heading (along y), its height along it
    across = corners[:, 1].max() - corners[:, 1].min()
    along = corners[:, 0].max() - corners[:, 0].min()
    assert across == pytest.approx(2 * h * math.tan(math.radians(35.0)))
    assert along == pytest.approx(2 * h * (CAMERA.height_px / 2) / CAMERA.fy_px)
    turned = footprint_corners(1.0, 2.0, h, 0.0, 0.0, math.pi / 2, RAYS)
    assert np.ptp(turned[:, 0]) == pytest.approx(across)  # facing +y: across is along x
    assert footprint_corners(1.0, 2.0, 0.0, 0.0, 0.0, 0.0, RAYS) is None  # on the floor


def test_the_two_sigma_ellipse_follows_the_covariance_eigenvectors() -> None:
    est = Estimate(0.0, 0.0, 0.0, 1.0, 0.0, ((0.04, 0.0, 0.0), (0.0, 0.01, 0.0), (0.0, 0.0, 0.001)))
    a, b, angle = est.ellipse_2sigma
    assert (a, b) == pytest.approx((0.4, 0.2)) and math.sin(angle) == pytest.approx(0.0, abs=1e-9)
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    rot = np.array([[c, -s], [s, c]])
    p = rot @ np.diag([0.09, 0.01]) @ rot.T
    est = Estimate(0.0, 0.0, 0.0, 1.0, 0.0, ((p[0, 0], p[0, 1], 0.0), (p[1, 0], p[1, 1], 0.0), (0.0, 0.0, 0.0)))
    a, b, angle = est.ellipse_2sigma
    assert (a, b) == pytest.approx((0.6, 0.2)) and math.tan(angle) == pytest.approx(1.0)
    lost = Estimate(0.0, 0.0, 0.0, 1.0, 0.0, ((math.nan,) * 3,) * 3)
    assert math.isnan(lost.ellipse_2sigma[0])


def test_an_ekf_record_with_a_null_is_no_estimate() -> None:
    record = {"t_s": 1.0, "x_m": 1.0, "y_m": 2.0, "z_m": 1.0, "yaw_rad": 0.5, "covariance": [[0.1, 0, 0]] * 3}
    assert Estimate.from_ekf(record).x_m == 1.0
    assert Estimate.from_ekf({**record, "x_m": None}) is None


def test_a_late_estimate_is_judged_against_the_truth_of_its_own_instant(scenario) -> None:
    scene = _scene(scenario)
    for k in range(11):  # flying +x at 1 m/s
        scene.truth(0, TruePose(k * 0.1, k * 0.1, 0.0, 1.0, 0.0))
    assert scene.truth_at(0, 0.55).x_m == pytest.approx(0.55)
    scene.estimate(0, Estimate(0.5, 0.5, 0.3, 1.0, 0.0, ((0.01, 0, 0), (0, 0.04, 0), (0, 0, 0.0))))
    err = scene.estimate_error(0)
    assert err["error_m"] == pytest.approx(0.3) and err["t_s"] == 0.5  # not against the newest truth (x = 1.0)
    assert (err["sigma_x_m"], err["sigma_y_m"]) == pytest.approx((0.1, 0.2))
    (body, estimate) = decoded(scene.team_update(1.0)).entities
    assert (body.id, estimate.id) == ("uav0", "uav0/estimate")
    (line,) = estimate.lines
    assert (line.points[1].x, line.points[1].y) == pytest.approx((0.5, 0.0))  # the error line's truth end
    assert scene.estimate_error(1) is None


def test_a_delivery_is_a_line_sender_to_receiver_that_fades_and_goes(scenario) -> None:
    scene = _scene(scenario)
    scene.truth(0, TruePose(0.0, 0.0, 0.0, 1.0, 0.0))
    scene.truth(2, TruePose(0.0, 3.0, 0.0, 1.0, 0.0))
    scene.delivery(0.0, 0, 2)
    (line,) = decoded(scene.mesh_update(0.0)).entities[0].lines
    assert [(p.x, p.y) for p in line.points] == [(0.0, 0.0), (3.0, 0.0)]
    assert line.color.a == pytest.approx(1.0) and line.color.r == pytest.approx(decoded(uav_color(0)).r)
    (line,) = decoded(scene.mesh_update(MESH_FADE_S / 2)).entities[0].lines
    assert line.color.a == pytest.approx(0.5)
    (entity,) = decoded(scene.mesh_update(MESH_FADE_S * 1.01)).entities
    assert not entity.lines  # gone: the entity stays, empty, so the last lines are cleared


def test_the_reflex_shows_for_a_moment_and_a_collision_stays(scenario) -> None:
    scene = _scene(scenario, 1)
    scene.truth(0, TruePose(2.0, 1.0, 1.0, 1.0, 0.0))
    scene.action(0, 2.0, "forward", "planner")
    assert not decoded(scene.team_update(2.0)).entities[0].spheres
    scene.action(0, 2.0, "go-left", "reflex")
    (body,) = decoded(scene.team_update(2.0 + REFLEX_SHOW_S / 2)).entities
    assert body.spheres and any("reflex: go-left" in t.text for t in body.texts)
    assert not decoded(scene.team_update(2.0 + REFLEX_SHOW_S * 1.5)).entities[0].spheres
    scene.collision(0, 2.5, "crashed: collision with pillar_sw")
    (body,) = decoded(scene.team_update(60.0)).entities
    assert any("pillar_sw" in t.text for t in body.texts)
    assert any(len(line.points) == 4 for line in body.lines)  # the cross


def test_explored_cells_keep_their_first_explorers_colour(scenario) -> None:
    scene = _scene(scenario)
    scene.explored(1, [3, 4])
    assert scene.explored_changed
    update = decoded(scene.explored_update(1.0))
    assert not scene.explored_changed
    scene.explored(2, [4, 5, 10_000])  # 4 is uav1's; an id off the grid is ignored
    (entity,) = decoded(scene.explored_update(2.0)).entities
    centres = {(c.pose.position.x, c.pose.position.y): c.color.r for c in entity.cubes}
    assert len(centres) == 3 and len(update.entities[0].cubes) == 2
    grid = scene.grid
    assert centres[tuple(grid.centers_m[4])] == pytest.approx(decoded(uav_color(1)).r)
    assert centres[tuple(grid.centers_m[5])] == pytest.approx(decoded(uav_color(2)).r)
