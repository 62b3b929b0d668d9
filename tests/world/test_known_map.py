"""Known map: voxel occupancy, point / segment collision, ray casting against analytic ranges."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.world import HORIZONTAL_SLAB_M, KnownMap, LevelClearance, Scenario, load_scenario
from companion.world._kernels import squared_edt
from tests.world.conftest import to_toml

V = 0.05


def test_grid_geometry_and_outside_is_occupied(map_one: KnownMap, scenario_one: Scenario) -> None:
    assert map_one.shape == (240, 260, 60)  # 12 m x 13 m x 3 m at 5 cm
    assert map_one.occupancy.dtype == np.uint8
    np.testing.assert_allclose(map_one.origin_m, [-6.0, -2.5, 0.0])
    pts = np.array(
        [
            [0.0, 0.0, 1.0],  # free
            [0.0, 0.0, -0.01],  # below the floor
            [0.0, 0.0, 3.01],  # above the ceiling
            [-6.1, 0.0, 1.0],  # beyond the outer wall
            [0.0, 10.6, 1.0],
            [-2.0, 2.5, 1.0],  # pillar
            [-4.3, 6.5, 0.3],  # coffee table
            [-4.3, 6.5, 0.6],  # above it
            [np.nan, 0.0, 1.0],
        ]
    )
    np.testing.assert_array_equal(
        map_one.is_occupied(pts), [False, True, True, True, True, True, True, False, True]
    )
    assert map_one.point_free(0.0, 0.0, 1.0)
    assert not map_one.point_free(2.0, 5.0, 1.0)  # wall


@pytest.mark.parametrize(
    ("origin", "direction", "max_range", "expected"),
    [
        ((0.0, 0.0, 1.0), (0, 1, 0), 20.0, 10.5),  # clear to the north outer wall
        ((0.0, 0.0, 1.0), (0, 1, 0), 4.0, 4.0),  # nothing within max range
        ((0.0, 6.0, 1.0), (1, 0, 0), 10.0, 0.9),  # west face of the NE partition
        ((0.0, 7.5, 1.0), (1, 0, 0), 10.0, 6.0),  # through the lintel door to the east wall
        ((0.0, 7.5, 2.5), (1, 0, 0), 10.0, 0.9),  # into the lintel
        ((0.0, 0.0, 1.0), (0, 0, -1), 5.0, 1.0),  # floor
        ((0.0, 0.0, 1.0), (0, 0, 1), 5.0, 2.0),  # ceiling
        ((-2.0, 0.0, 1.0), (0, 1, 0), 5.0, 2.25),  # pillar_sw south face
        ((-4.3, 6.5, 2.0), (0, 0, -1), 5.0, 1.55),  # onto the coffee table top (0.45 m)
        ((-2.0, 2.5, 1.0), (1, 0, 0), 5.0, 0.0),  # origin inside a pillar
    ],
)
def test_raycast_known_distances(map_one: KnownMap, origin, direction, max_range, expected) -> None:
    r = map_one.raycast(origin, direction, max_range)
    assert abs(r - expected) <= V
    assert r <= max_range


def test_raycast_diagonal_and_unnormalised_direction(map_one: KnownMap) -> None:
    # 45 deg in the x-y plane from (0, 3, 1) towards +x +y: the partition's west face x = 0.9 is
    # reached at t = 0.9 * sqrt(2) (y = 3.9 < 5, below the wall's start at y = 5 ... 9 -> it
    # misses the wall piece x in [0.9, 1.1], y in [5, 9]) and continues; compare with analytic.
    o = np.array([0.0, 3.0, 1.0])
    d = np.array([3.0, 3.0, 0.0])
    r = map_one.raycast(o, d, 20.0)
    a = map_one.raycast_analytic(o[None], d[None], 20.0)[0]
    assert r == pytest.approx(a, abs=V)
    with pytest.raises(ValueError):
        map_one.raycast(o, (0.0, 0.0, 0.0), 4.0)


def _random_free_rays(m: KnownMap, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo = m.origin_m + 0.01
    hi = m.upper_m - 0.01
    o = rng.uniform(lo, hi, size=(n, 3))
    o = o[~m.is_occupied(o)]
    d = rng.normal(size=o.shape)
    return o, d


def test_batch_equals_single(map_two: KnownMap) -> None:
    o, d = _random_free_rays(map_two, 300, seed=1)
    batch = map_two.raycast_batch(o, d, 4.0)
    single = np.array([map_two.raycast(oi, di, 4.0) for oi, di in zip(o, d, strict=True)])
    np.testing.assert_array_equal(batch, single)
    assert np.all((batch >= 0) & (batch <= 4.0))
    assert np.any(batch == 4.0) and np.any(batch < 4.0)
    # deterministic across calls (parallel loop)
    np.testing.assert_array_equal(batch, map_two.raycast_batch(o, d, 4.0))


@pytest.mark.parametrize("which", ["one", "two"])
def test_voxel_matches_analytic_on_grid_aligned_scenarios(
    which: str, map_one: KnownMap, map_two: KnownMap
) -> None:
    # every face of the shipped scenarios is on the 5 cm lattice: the voxel cast is exact
    m = map_one if which == "one" else map_two
    o, d = _random_free_rays(m, 20000, seed=2)
    vox = m.raycast_batch(o, d, 6.0)
    ana = m.raycast_analytic(o, d, 6.0)
    err = np.abs(vox - ana)
    assert err.max() < 1e-6
    assert np.mean(ana < 6.0) > 0.5  # most rays hit something


def test_voxel_error_is_bounded_off_lattice(tmp_path: Path) -> None:
    # boxes whose faces are off the voxel lattice: typical error well below a voxel; rays grazing
    # a face or passing within v/2 of an edge can differ by more, but the voxel hit point always
    # lies within sqrt(3)/2 v of the true solid
    doc = {
        "name": "off_lattice",
        "hall": {"x_min_m": -2.013, "x_max_m": 2.031, "y_min_m": -2.0, "y_max_m": 2.0, "ceiling_m": 2.517},
        "grid": {"voxel_m": 0.05},
        "pillars": [
            {"name": "a", "center_m": [0.537, 0.411], "size_m": [0.333, 0.271]},
            {"name": "b", "center_m": [-1.01, -0.77], "size_m": [0.61, 0.19], "height_m": 1.27},
        ],
        "furniture": [
            {"name": "t", "kind": "table", "center_m": [-0.4, 1.1], "size_m": [0.73, 0.52], "height_m": 0.712}
        ],
        "starts": [{"position_m": [0.0, -1.5, 0.2]}],
        "targets": [{"name": "T", "position_m": [1.5, 1.5], "tag_id": 0}],
    }
    path = tmp_path / "off.toml"
    path.write_text(to_toml(doc))
    m = KnownMap(load_scenario(path))
    o, d = _random_free_rays(m, 20000, seed=3)
    err = np.abs(m.raycast_batch(o, d, 5.0) - m.raycast_analytic(o, d, 5.0))
    assert np.median(err) < V / 2
    assert np.percentile(err, 90) <= V
    # every voxel hit point lies within sqrt(3)/2 v of the true solid (boxes or outside the hall)
    vox = m.raycast_batch(o, d, 5.0)
    hit = vox < 5.0
    p = o[hit] + vox[hit, None] * (d[hit] / np.linalg.norm(d[hit], axis=1, keepdims=True))
    lo_h, hi_h = m.origin_m, m.upper_m
    d_out = np.clip(np.min(np.minimum(p - lo_h, hi_h - p), axis=1), 0.0, None)
    d_box = np.min([[b.distance_m(q) for b in m.boxes] for q in p], axis=1)
    assert np.all(np.minimum(d_out, d_box) <= np.sqrt(3) / 2 * V + 1e-9)
    # a ray along +x hitting a face perpendicularly is off by at most v/2
    r = m.raycast((-1.5, 0.411, 1.0), (1.0, 0.0, 0.0), 5.0)
    assert abs(r - (0.537 - 0.333 / 2 + 1.5)) <= V / 2 + 1e-9


def test_segment_free_with_and_without_radius(map_one: KnownMap) -> None:
    # through the 1.4 m south door of the NE room (wall y in [4.9, 5.1], gap x in [2.8, 4.2])
    assert map_one.segment_free((3.5, 4.0, 1.0), (3.5, 6.0, 1.0))
    assert map_one.segment_free((3.5, 4.0, 1.0), (3.5, 6.0, 1.0), radius_m=0.5)
    assert not map_one.segment_free((3.5, 4.0, 1.0), (3.5, 6.0, 1.0), radius_m=0.8)
    assert not map_one.segment_free((2.0, 4.0, 1.0), (2.0, 6.0, 1.0))  # into the wall
    # passing 0.3 m west of pillar_sw (x in [-2.25, -1.75])
    a, b = (-2.55, 1.0, 1.0), (-2.55, 4.0, 1.0)
    assert map_one.segment_free(a, b)
    assert map_one.segment_free(a, b, radius_m=0.2)
    assert not map_one.segment_free(a, b, radius_m=0.4)
    # over the coffee table (0.45 m) but not through it
    assert map_one.segment_free((-4.3, 5.5, 0.6), (-4.3, 7.0, 0.6))
    assert not map_one.segment_free((-4.3, 5.5, 0.3), (-4.3, 7.0, 0.3))
    # end points inside obstacles or outside the hall
    assert not map_one.segment_free((-2.0, 2.5, 1.0), (0.0, 0.0, 1.0))
    assert not map_one.segment_free((0.0, 0.0, 1.0), (0.0, 11.0, 1.0))
    assert map_one.segment_free((0.0, 0.0, 1.0), (0.0, 0.0, 1.0))


def test_clearance(map_one: KnownMap) -> None:
    # (0, 6, 1): nearest obstacle is the partition's west face at x = 0.9
    assert map_one.clearance_m(0.0, 6.0, 1.0) == pytest.approx(0.9, abs=V)
    assert map_one.clearance_m(-2.0, 2.5, 1.0) == 0.0
    assert map_one.clearance_m(0.0, 0.0, 0.52) == pytest.approx(0.5, abs=V)  # floor below
    c = map_one.clearance_field_m
    assert c.shape == map_one.shape and c.dtype == np.float32


def test_squared_edt_matches_brute_force() -> None:
    rng = np.random.default_rng(4)
    occ = (rng.random((9, 11, 7)) < 0.08).astype(np.uint8)
    occ[0, 0, 0] = 1
    got = squared_edt(occ)
    occupied = np.argwhere(occ != 0)
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in occ.shape], indexing="ij"), axis=-1).reshape(-1, 3)
    brute = np.min(((grid[:, None, :] - occupied[None, :, :]) ** 2).sum(axis=2), axis=1).reshape(occ.shape)
    np.testing.assert_array_equal(got, brute.astype(np.float32))


def test_batch_rejects_bad_input(map_one: KnownMap) -> None:
    with pytest.raises(ValueError):
        map_one.raycast_batch(np.zeros((3, 3)), np.zeros((3, 3)), 1.0)
    with pytest.raises(ValueError):
        map_one.raycast_batch(np.zeros((3, 3)), np.ones((2, 3)), 1.0)
    assert map_one.raycast_batch(np.zeros((0, 3)), np.zeros((0, 3)), 1.0).shape == (0,)


def test_coarser_voxels(scenario_one: Scenario) -> None:
    m = KnownMap(scenario_one, voxel_m=0.1)
    assert m.shape == (120, 130, 30)
    r = m.raycast((0.0, 6.0, 1.0), (1.0, 0.0, 0.0), 10.0)
    assert abs(r - 0.9) <= 0.1
    assert math.isclose(m.raycast((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), 20.0), 10.5, abs_tol=0.1)


# In a process of its own: the kernels' signatures depend on every call the process made before.
_ONE_SIGNATURE_EACH = r"""
import numpy as np
from companion.world import KnownMap, _kernels, load_scenario
km = KnownMap(load_scenario(__import__("sys").argv[1]))
km.warm_up()
row = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (1, 3))  # a read-only, C-contiguous view
km.raycast_batch(row, row, 4)
km.raycast_batch(np.tile([0.0, 0.0, 1.0], (2000, 1)), np.broadcast_to([1.0, 0.0, 0.0], (2000, 3)), 4.0)
km.raycast(row[0], (1, 0, 0), 4)
km.is_occupied(row)
km.segment_free(row[0], (1.0, 0.0, 1.0))
km.landing_spots(0, 0, 1.0, 0.5)
kernels = (_kernels.raycast_one, _kernels.raycast_many_serial, _kernels.raycast_many, _kernels.points_occupied,
           _kernels.squared_edt)
print([len(k.signatures) for k in kernels])
"""


def test_warm_up_builds_the_one_kernel_signature_every_query_uses() -> None:
    """Whatever a caller passes (read-only views, lists, ints), a query after warm_up compiles nothing new."""
    import subprocess
    import sys

    from tests.conftest import ROOT, SCENARIO_ONE

    proc = subprocess.run([sys.executable, "-c", _ONE_SIGNATURE_EACH, str(SCENARIO_ONE)], capture_output=True,
                          text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[1, 1, 1, 1, 1]"


def test_the_horizontal_clearance_leaves_the_ceiling_and_the_floor_out(map_one: KnownMap) -> None:
    """0.4 m below scenario one's 3 m ceiling, 0.8 m south of pillar_sw's face (y 2.25): the 3-D clearance is the
    ceiling's 0.4 m, the horizontal one the pillar's 0.8 m; beside the pillar, mid-height, both are the pillar's."""
    full = LevelClearance(map_one, cap_m=1.5)
    flat = LevelClearance(map_one, cap_m=1.5, slab_m=HORIZONTAL_SLAB_M)
    under_ceiling = np.array([[-2.0, 1.45, 2.6]])
    assert full.at(under_ceiling)[0] == pytest.approx(0.4, abs=0.03)
    assert flat.at(under_ceiling)[0] == pytest.approx(0.8, abs=0.03)
    beside = np.array([[-2.0, 1.95, 1.5]])
    assert flat.at(beside)[0] == pytest.approx(full.at(beside)[0], abs=1e-6) == pytest.approx(0.3, abs=0.03)
    assert flat.horizontal and not full.horizontal
