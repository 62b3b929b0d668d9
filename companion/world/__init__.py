"""The world model shared by the companion and the simulator harness.

Scenario files (:func:`load_scenario`), the known voxel map with collision queries and ray
casting (:class:`KnownMap`), a ranger's field of view (:class:`BeamFan`), the map's clearance layer by layer
(:class:`LevelClearance`), the exploration grid (:class:`ExplorationGrid`) and a top-view renderer
(:func:`render_top_view`).
World frame: ENU, metres, z = 0 on the floor.
"""

from companion.world.beams import MODEL_FAN, VL53L1X_FOV_DEG, BeamFan
from companion.world.clearance import HORIZONTAL_SLAB_M, LevelClearance, exact_cap_m
from companion.world.grid import ExplorationGrid
from companion.world.known_map import KnownMap, raycast_boxes_analytic
from companion.world.render import height_color_bgr, render_top_view, top_view_size_px
from companion.world.scenario import (
    Box,
    Door,
    Hall,
    Scenario,
    ScenarioError,
    StartPose,
    Target,
    Wall,
)
from companion.world.scenario_file import load_scenario

__all__ = [
    "HORIZONTAL_SLAB_M",
    "MODEL_FAN",
    "VL53L1X_FOV_DEG",
    "BeamFan",
    "Box",
    "Door",
    "ExplorationGrid",
    "Hall",
    "KnownMap",
    "LevelClearance",
    "Scenario",
    "ScenarioError",
    "StartPose",
    "Target",
    "Wall",
    "exact_cap_m",
    "height_color_bgr",
    "load_scenario",
    "raycast_boxes_analytic",
    "render_top_view",
    "top_view_size_px",
]
