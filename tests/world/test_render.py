"""Top-view rendering."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from companion.world import (
    ExplorationGrid,
    KnownMap,
    Scenario,
    height_color_bgr,
    render_top_view,
    top_view_size_px,
)


def test_png_has_expected_size_and_content(tmp_path: Path, scenario_one: Scenario, map_one: KnownMap) -> None:
    out = tmp_path / "maps" / "one.png"
    img = render_top_view(scenario_one, map_one, ExplorationGrid(scenario_one), out, px_per_m=40)
    assert out.is_file()
    png = cv2.imread(str(out))
    w, h = top_view_size_px(scenario_one, 40)
    assert png.shape == (h, w, 3) == img.shape
    np.testing.assert_array_equal(png, img)
    # the hall occupies 12 m x 13 m at 40 px/m plus fixed margins
    assert (w, h) == (64 + 480 + 190, 56 + 520 + 70)

    def px(x: float, y: float) -> tuple[int, int]:
        return int(56 + (10.5 - y) * 40), int(64 + (x + 6.0) * 40)

    full = height_color_bgr(3.0, 3.0)
    assert tuple(int(c) for c in png[px(2.0, 2.5)]) == full  # pillar centre, full height
    assert tuple(int(c) for c in png[px(-4.5, 7.75)]) == height_color_bgr(0.8, 3.0)  # sofa
    assert tuple(int(c) for c in png[px(3.5, 5.0)]) != full  # the door gap is not wall
    assert tuple(int(c) for c in png[px(2.0, 5.0)]) == full  # the wall beside it is


def test_scale_and_extra_starts(tmp_path: Path, scenario_two: Scenario) -> None:
    out = tmp_path / "two.png"
    img = render_top_view(scenario_two, path_png=out, px_per_m=20, n_uavs=6)
    assert img.shape[1::-1] == top_view_size_px(scenario_two, 20) == (64 + 440 + 190, 56 + 340 + 70)
    assert cv2.imread(str(out)).shape == img.shape
    assert not np.array_equal(img, render_top_view(scenario_two, px_per_m=20))  # extra starts drawn
