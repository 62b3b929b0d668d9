"""The renderer's fast paths (vectorised face culling, saturating noise) draw the frames of the plain ones."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.world import Scenario, load_scenario
from sitl_harness.camera import CameraRenderer
from tests.conftest import SCENARIO_ONE, SCENARIO_TWO


def _poses(scenario: Scenario, rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, float, float, float]]:
    """Hard cases first (inside, on and beside boxes, against the walls, at the ceiling, over a tag partly in view,
    strongly tilted), then uniform poses over the hall."""
    hall = scenario.hall
    poses: list[tuple[np.ndarray, float, float, float]] = []

    def tilt() -> tuple[float, float, float]:
        return (float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-math.pi, math.pi)))

    for box in scenario.boxes:
        lo, hi = np.asarray(box.min_m, float), np.asarray(box.max_m, float)
        mid = (lo + hi) / 2
        z_top = min(hi[2], hall.ceiling_m - 0.05)
        for p in ([mid[0], mid[1], mid[2]],                           # inside
                  [mid[0], mid[1], z_top + 0.01],                     # just above the top
                  [lo[0] - 0.03, mid[1], min(1.0, z_top)],            # grazing a side
                  [hi[0] + 0.2, hi[1] + 0.2, z_top],                  # beside a corner, level with the top
                  [lo[0] + 0.01, lo[1] - 0.01, 0.5 * z_top]):         # on an edge
            poses.append((np.array(p, float), *tilt()))
    for p in ([hall.x_min_m + 0.05, 0.0, 1.0], [hall.x_max_m - 0.02, hall.y_max_m - 0.02, 1.5],
              [0.0, hall.y_min_m + 0.01, hall.ceiling_m - 0.01], [0.0, 0.0, hall.ceiling_m - 0.3]):
        poses.append((np.array(p, float), *tilt()))
    for t in scenario.targets.values():  # the tag at the image's edge: partly visible
        for dx, dy in ((0.9, 0.0), (0.0, 0.75), (-0.8, -0.6)):
            poses.append((np.array([t.x_m + dx, t.y_m + dy, 1.2]), 0.1, -0.1, float(rng.uniform(-math.pi, math.pi))))
    for _ in range(n):
        p = np.array([rng.uniform(hall.x_min_m, hall.x_max_m), rng.uniform(hall.y_min_m, hall.y_max_m),
                      rng.uniform(0.1, hall.ceiling_m - 0.05)])
        poses.append((p, *tilt()))
    return poses


@pytest.mark.parametrize("path", [SCENARIO_ONE, SCENARIO_TWO], ids=["one", "two"])
def test_culled_frames_equal_drawing_every_face(path: Path) -> None:
    scenario = load_scenario(path)
    culled = CameraRenderer(scenario, seed=3)
    every = CameraRenderer(scenario, seed=3, cull=False)
    drawn = {"culled": 0, "every": 0}

    def counting(renderer: CameraRenderer, key: str) -> None:
        fill = renderer._fill_face

        def wrapped(*args: object) -> None:
            drawn[key] += 1
            fill(*args)

        renderer._fill_face = wrapped  # type: ignore[method-assign]

    counting(culled, "culled")
    counting(every, "every")
    poses = _poses(scenario, np.random.default_rng(17), 150)
    for pos, roll, pitch, yaw in poses:
        a = culled.render_clean(pos, roll, pitch, yaw)
        b = every.render_clean(pos, roll, pitch, yaw)
        assert np.array_equal(a, b), (pos, roll, pitch, yaw)
    assert drawn["culled"] < drawn["every"] / 3  # the point of culling: most faces never reach _fill_face


def test_noise_is_added_as_a_clipped_int16_sum() -> None:
    scenario = load_scenario(SCENARIO_ONE)
    r = CameraRenderer(scenario, seed=3, noise_seed=11)
    assert r._noise is not None
    up, down = r._noise
    bank = up.astype(np.int16) - down.astype(np.int16)
    assert np.all((up == 0) | (down == 0))
    cam = r.camera
    for i, pose in enumerate([((0.0, 1.0, 1.2), 0.05, 0.0, 0.3), ((-3.0, 4.5, 0.6), 0.0, -0.1, 2.0)]):
        frame = r.render(*pose, frame_index=100 + i)
        rng = np.random.default_rng([11, 104_729, 100 + i])
        k = int(rng.integers(up.shape[0]))
        oy, ox = (int(v) for v in rng.integers(0, up.shape[1] - cam.height_px, size=2))
        blurred = cv2.GaussianBlur(r.render_clean(*pose), (0, 0), cam.blur_sigma_px)
        noise = bank[k, oy:oy + cam.height_px, ox:ox + cam.width_px]
        assert np.array_equal(frame, np.clip(blurred.astype(np.int16) + noise, 0, 255).astype(np.uint8))
