"""Scenario files: the shipped scenarios, validation errors and extra start poses."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.world import ExplorationGrid, KnownMap, Scenario, ScenarioError, load_scenario
from companion.world.scenario_file import MAX_VOXELS
from tests.world.conftest import to_toml

PAPER = {
    "scenario_one": {
        "starts": [(-3.5, -1.0, 0.2), (0.0, -1.0, 0.2), (3.5, -1.0, 0.2)],
        "targets": {"P1": (-4.0, 5.0, 1), "P2": (3.5, 7.5, 2)},
    },
    "scenario_two": {
        "starts": [(-2.5, -1.0, 0.2), (0.0, -1.0, 0.2), (2.5, -1.0, 0.2)],
        "targets": {"P3": (-7.0, 10.0, 3), "P4": (9.0, 6.0, 4)},
    },
}


@pytest.fixture(params=["scenario_one", "scenario_two"])
def shipped(request, scenario_one: Scenario, scenario_two: Scenario) -> Scenario:
    return {"scenario_one": scenario_one, "scenario_two": scenario_two}[request.param]


def test_paper_starts_and_targets_exact(shipped: Scenario) -> None:
    paper = PAPER[shipped.name]
    assert [(s.x_m, s.y_m, s.z_m) for s in shipped.starts] == paper["starts"]
    assert all(s.yaw_rad == pytest.approx(math.pi / 2) for s in shipped.starts)
    assert {n: (t.x_m, t.y_m, t.tag_id) for n, t in shipped.targets.items()} == paper["targets"]
    assert shipped.cell_size_m == 1.0
    assert shipped.voxel_m == 0.05
    assert shipped.tag_family == "tag36h11"
    assert shipped.source.name == f"{shipped.name}.toml"


def test_scenario_two_is_larger_and_more_cluttered(scenario_one: Scenario, scenario_two: Scenario) -> None:
    h1, h2 = scenario_one.hall, scenario_two.hall
    assert h2.width_m * h2.depth_m > 1.5 * h1.width_m * h1.depth_m
    assert len(scenario_two.boxes) > len(scenario_one.boxes)
    assert h1.ceiling_m == pytest.approx(3.0)
    assert h2.ceiling_m == pytest.approx(3.5)
    assert sum(len(w.doors) for w in scenario_two.walls) >= 6


def test_starts_and_targets_have_half_metre_clearance(shipped: Scenario) -> None:
    h = shipped.hall
    grid = ExplorationGrid(shipped)
    for s in shipped.starts:
        assert min(b.distance_m((s.x_m, s.y_m, s.z_m)) for b in shipped.boxes) >= 0.5
        assert h.x_min_m + 0.5 <= s.x_m <= h.x_max_m - 0.5 and h.y_min_m + 0.5 <= s.y_m <= h.y_max_m - 0.5
    for t in shipped.targets.values():
        assert min(b.distance_xy_m(t.x_m, t.y_m) for b in shipped.boxes if b.on_floor) >= 0.5
        assert h.x_min_m + 0.5 <= t.x_m <= h.x_max_m - 0.5 and h.y_min_m + 0.5 <= t.y_m <= h.y_max_m - 0.5
        assert grid.searchable[grid.cell_id(t.x_m, t.y_m)]


def test_corridors_reach_every_searchable_cell(shipped: Scenario) -> None:
    """At flight height (1 m) one free region of clearance >= 0.6 m (a 1.2 m corridor) joins all
    starts and targets, and the region of clearance >= 0.3 m (the safety distance d_c) touches
    every searchable cell."""
    m = KnownMap(shipped)
    v = m.voxel_m
    free = np.pad(~m.occupancy_slice(1.0), 1, constant_values=False).astype(np.uint8)
    clear_m = (cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1] - 0.5) * v

    def pix(x: float, y: float) -> tuple[int, int]:
        return int((x - m.origin_m[0]) / v), int((y - m.origin_m[1]) / v)

    _, wide = cv2.connectedComponents((clear_m >= 0.6 - 1e-6).astype(np.uint8), connectivity=8)
    s0 = wide[pix(shipped.starts[0].x_m, shipped.starts[0].y_m)]
    assert s0 > 0
    points = [(s.x_m, s.y_m) for s in shipped.starts] + [(t.x_m, t.y_m) for t in shipped.targets.values()]
    assert all(wide[pix(x, y)] == s0 for x, y in points)

    _, safe = cv2.connectedComponents((clear_m >= 0.3).astype(np.uint8), connectivity=8)
    main = safe == safe[pix(shipped.starts[0].x_m, shipped.starts[0].y_m)]
    xs = m.origin_m[0] + (np.arange(m.shape[0]) + 0.5) * v
    ys = m.origin_m[1] + (np.arange(m.shape[1]) + 0.5) * v
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    grid = ExplorationGrid(shipped)
    reached = np.zeros(grid.n_cells, dtype=bool)
    ids = grid.cell_ids(np.column_stack([gx[main], gy[main]]))
    reached[ids[ids >= 0]] = True
    assert not np.any(grid.searchable & ~reached)


def test_walls_are_cut_at_doors(scenario_one: Scenario) -> None:
    def solid(x: float, y: float, z: float) -> bool:
        return any(b.distance_m((x, y, z)) == 0.0 for b in scenario_one.boxes)

    assert not solid(3.5, 5.0, 1.0)  # full-height south door of the NE room
    assert not solid(3.5, 5.0, 2.9)
    assert solid(2.0, 5.0, 1.0)  # wall beside it
    assert not solid(1.0, 7.5, 1.0)  # west door, under its lintel
    assert solid(1.0, 7.5, 2.5)  # the lintel
    kinds = {b.kind for b in scenario_one.boxes}
    assert {"wall", "lintel", "pillar", "sofa", "table"} <= kinds


# ------------------------------------------------------------------------------------------
# validation
# ------------------------------------------------------------------------------------------

BASE: dict = {
    "name": "tiny",
    "hall": {"x_min_m": -3.0, "x_max_m": 3.0, "y_min_m": -2.0, "y_max_m": 6.0, "ceiling_m": 3.0},
    "grid": {"cell_size_m": 1.0, "voxel_m": 0.1},
    "walls": [
        {
            "name": "w",
            "start_m": [-3.0, 2.0],
            "end_m": [3.0, 2.0],
            "thickness_m": 0.2,
            "doors": [{"name": "d", "center_m": [0.0, 2.0], "width_m": 1.4}],
        }
    ],
    "pillars": [{"name": "p", "center_m": [2.0, 4.0], "size_m": [0.5, 0.5]}],
    "furniture": [
        {"name": "sofa", "kind": "sofa", "center_m": [-2.0, 4.0], "size_m": [1.0, 0.8], "height_m": 0.8}
    ],
    "starts": [
        {"position_m": [-1.0, -1.0, 0.2], "yaw_deg": 90.0},
        {"position_m": [1.0, -1.0, 0.2], "yaw_deg": 90.0},
    ],
    "targets": [
        {"name": "P1", "position_m": [0.0, 4.0], "tag_id": 1},
        {"name": "P2", "position_m": [0.0, 0.0], "tag_id": 2},
    ],
}


def _write(tmp_path: Path, doc: dict, name: str = "bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(to_toml(doc))
    return path


def test_base_document_is_valid(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path, BASE, "ok.toml"))
    assert sc.voxel_m == 0.1
    assert len(sc.boxes) == 4  # two wall pieces, pillar, sofa
    assert sc.targets["P1"].tag_size_m == 0.3


def _mut(path: tuple, value: object) -> dict:
    doc = copy.deepcopy(BASE)
    node = doc
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


BAD_CASES = [
    # (id, document, key expected in the message, value expected in the message)
    ("unknown top-level key", _mut(("colour",), "red"), "colour", "'red'"),
    ("unknown nested key", _mut(("targets", 0, "size"), 3), "targets.P1.size", "3"),
    ("unknown door key", _mut(("walls", 0, "doors", 0, "swing"), "in"), "walls.w.doors[0].swing", "'in'"),
    ("missing name", _mut(("name",), KeyError), "name", "None"),
    ("missing ceiling", _mut(("hall", "ceiling_m"), KeyError), "hall.ceiling_m", "None"),
    ("wrong type number", _mut(("hall", "x_min_m"), "left"), "hall.x_min_m", "'left'"),
    ("wrong type bool", _mut(("hall", "x_max_m"), True), "hall.x_max_m", "True"),
    ("wrong type tag id", _mut(("targets", 0, "tag_id"), 1.5), "targets.P1.tag_id", "1.5"),
    (
        "wrong vector length",
        _mut(("starts", 0, "position_m"), [0.0, -1.0]),
        "starts[0].position_m",
        "[0.0, -1.0]",
    ),
    ("wrong type table", _mut(("hall",), 5), "hall", "5"),
    (
        "start inside obstacle",
        _mut(("starts", 1, "position_m"), [2.0, 4.0, 0.2]),
        "starts[1]",
        "[2.0, 4.0, 0.2]",
    ),
    (
        "start near obstacle",
        _mut(("starts", 1, "position_m"), [2.0, 3.65, 0.2]),
        "starts[1]",
        "[2.0, 3.65, 0.2]",
    ),
    (
        "overlapping starts",
        _mut(("starts", 1, "position_m"), [-0.6, -1.0, 0.2]),
        "starts[1]",
        "[-0.6, -1.0, 0.2]",
    ),
    (
        "start above ceiling",
        _mut(("starts", 0, "position_m"), [-1.0, -1.0, 3.2]),
        "starts[0]",
        "[-1.0, -1.0, 3.2]",
    ),
    (
        "start outside hall",
        _mut(("starts", 0, "position_m"), [-4.0, -1.0, 0.2]),
        "starts[0]",
        "[-4.0, -1.0, 0.2]",
    ),
    ("target inside obstacle", _mut(("targets", 0, "position_m"), [-2.0, 4.1]), "targets.P1", "[-2.0, 4.1]"),
    ("target inside wall", _mut(("targets", 0, "position_m"), [2.0, 2.0]), "targets.P1", "[2.0, 2.0]"),
    ("target outside hall", _mut(("targets", 1, "position_m"), [0.0, 7.0]), "targets.P2", "[0.0, 7.0]"),
    ("zero pillar size", _mut(("pillars", 0, "size_m"), [0.5, 0.0]), "pillars.p.size_m", "[0.5, 0.0]"),
    ("negative thickness", _mut(("walls", 0, "thickness_m"), -0.2), "walls.w.thickness_m", "-0.2"),
    ("zero cell size", _mut(("grid", "cell_size_m"), 0.0), "grid.cell_size_m", "0.0"),
    ("zero door width", _mut(("walls", 0, "doors", 0, "width_m"), 0), "walls.w.doors[0].width_m", "0"),
    ("zero furniture height", _mut(("furniture", 0, "height_m"), 0.0), "furniture.sofa.height_m", "0.0"),
    ("inverted hall", _mut(("hall", "x_max_m"), -4.0), "hall.x_max_m", "-4.0"),
    ("duplicate target name", _mut(("targets", 1, "name"), "P1"), "targets[1].name", "'P1'"),
    ("duplicate tag id", _mut(("targets", 1, "tag_id"), 1), "targets.P2.tag_id", "1"),
    ("tag id out of family", _mut(("targets", 1, "tag_id"), 600), "targets.P2.tag_id", "600"),
    ("door beyond wall", _mut(("walls", 0, "doors", 0, "width_m"), 7.0), "walls.w.doors[0].width_m", "7.0"),
    ("diagonal wall", _mut(("walls", 0, "end_m"), [3.0, 3.0]), "walls.w.end_m", "[3.0, 3.0]"),
    (
        "door off the wall",
        _mut(("walls", 0, "doors", 0, "center_m"), [0.0, 2.5]),
        "walls.w.doors[0].center_m",
        "[0.0, 2.5]",
    ),
    (
        "lintel above wall",
        _mut(("walls", 0, "doors", 0, "lintel_m"), 3.0),
        "walls.w.doors[0].lintel_m",
        "3.0",
    ),
    ("furniture above ceiling", _mut(("furniture", 0, "height_m"), 4.0), "furniture.sofa.height_m", "4.0"),
    ("no starts", _mut(("starts",), []), "starts", "[]"),
    ("unsupported tag family", _mut(("tag_family",), "tag25h9"), "tag_family", "'tag25h9'"),
    ("a number of 401 digits", _mut(("hall", "x_max_m"), int("9" * 401)), "hall.x_max_m", "9" * 401),
    (
        "a coordinate of 401 digits",
        _mut(("targets", 0, "position_m"), [int("9" * 401), 4.0]),
        "targets.P1.position_m",
        "9" * 401,
    ),
    ("a grid of 1.4e14 voxels", _mut(("grid", "voxel_m"), 0.0001), "grid.voxel_m", "0.0001"),
]


@pytest.mark.parametrize(("doc", "key", "value"), [c[1:] for c in BAD_CASES], ids=[c[0] for c in BAD_CASES])
def test_invalid_scenarios_are_rejected(tmp_path: Path, doc: dict, key: str, value: str) -> None:
    path = _write(tmp_path, doc)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: {key} = ")
    assert value in msg
    assert info.value.key == key
    assert isinstance(info.value, ValueError)


def test_invalid_toml_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\nname = "y"\n')
    with pytest.raises(ScenarioError, match=r"broken\.toml.*not valid TOML"):
        load_scenario(path)
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match=f"{tmp_path}: <file> = '{tmp_path}': a folder, not a scenario file"):
        load_scenario(tmp_path)
    path.write_bytes(b'name = "\xff"\n')
    with pytest.raises(ScenarioError, match=r"broken\.toml: <toml> = 'invalid start byte at byte 8': not valid TOML"):
        load_scenario(path)
    path.write_text("name = " + "1" * 5000 + "\n")
    with pytest.raises(ScenarioError, match=r"broken\.toml: <toml> = 'Exceeds the limit .*': not valid TOML"):
        load_scenario(path)


def test_the_known_map_is_bounded_and_the_error_says_what_fits(tmp_path: Path) -> None:
    path = _write(tmp_path, _mut(("grid", "voxel_m"), 0.0001))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert "60000 x 80000 x 30000 = 1.44e+14 voxels, more than 100,000,000" in str(info.value)
    smallest = float(str(info.value).rsplit(">= ", 1)[1])
    assert smallest == 0.012  # (6 x 8 x 3 m^3 / 1e8)^(1/3) = 0.0113 m, rounded up to the millimetre
    fits = load_scenario(_write(tmp_path, _mut(("grid", "voxel_m"), smallest)))
    assert math.prod(math.ceil(e / smallest - 1e-9) for e in (6.0, 8.0, 3.0)) <= MAX_VOXELS
    assert fits.voxel_m == smallest


# ------------------------------------------------------------------------------------------
# starts_for
# ------------------------------------------------------------------------------------------


def _check_layout(sc: Scenario, starts: list, n: int) -> None:
    assert len(starts) == n
    assert starts[: len(sc.starts)] == list(sc.starts)
    pts = np.array([(s.x_m, s.y_m, s.z_m) for s in starts])
    d = np.linalg.norm(pts[:, None] - pts[None, :], axis=2) + np.eye(n) * 1e9
    extra = range(len(sc.starts), n)
    h = sc.hall
    for i in extra:
        assert d[i].min() >= 1.0 - 1e-9
        s = starts[i]
        assert (s.y_m, s.z_m, s.yaw_rad) == (sc.starts[0].y_m, sc.starts[0].z_m, sc.starts[0].yaw_rad)
        assert min(b.distance_m((s.x_m, s.y_m, s.z_m)) for b in sc.boxes) >= 0.5 - 1e-9
        assert h.x_min_m + 0.5 - 1e-9 <= s.x_m <= h.x_max_m - 0.5 + 1e-9


def test_starts_for_small_counts_are_the_files(shipped: Scenario) -> None:
    assert shipped.starts_for(2) == list(shipped.starts[:2])
    assert shipped.starts_for(3) == list(shipped.starts)


def test_starts_for_six_is_safe_and_deterministic(shipped: Scenario) -> None:
    six = shipped.starts_for(6)
    _check_layout(shipped, six, 6)
    assert six == shipped.starts_for(6)


def test_starts_for_packs_the_line(scenario_one: Scenario) -> None:
    # free line x in [-5.5, 5.5] with starts at -3.5, 0, 3.5 holds 8 extras at >= 1 m spacing
    eleven = scenario_one.starts_for(11)
    _check_layout(scenario_one, eleven, 11)
    with pytest.raises(ScenarioError) as info:
        scenario_one.starts_for(12)
    msg = str(info.value)
    assert "scenario_one.toml" in msg and "starts_for(n_uavs) = 12" in msg and "cannot fit" in msg


def test_starts_for_rejects_bad_counts(scenario_two: Scenario) -> None:
    with pytest.raises(ScenarioError, match="cannot fit"):
        scenario_two.starts_for(40)
    with pytest.raises(ScenarioError, match=">= 1"):
        scenario_two.starts_for(0)
