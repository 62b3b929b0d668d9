"""The search model (Ob-Dec-POMDP) and AbtPolicy: kinematics, rewards, footprint, heuristic, peers."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from companion.actions import SEARCH_ACTIONS, Action, ActionSpeeds, CarriedMotion, Pose, apply_action
from companion.config import load_config
from companion.planner.search import REWARDS, AbstractSearchSim, AbtPolicy, SearchModel, SearchParams, divided_zone
from companion.planner.search import kernels as sk
from companion.world import ExplorationGrid, KnownMap, LevelClearance, load_scenario

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def world() -> tuple[KnownMap, ExplorationGrid]:
    sc = load_scenario(ROOT / "scenarios" / "scenario_one.toml")
    return KnownMap(sc), ExplorationGrid(sc)


@pytest.fixture(scope="module")
def model_a(world) -> SearchModel:
    return SearchModel(*world, params=SearchParams(reward_option="A"))


@pytest.fixture(scope="module")
def model_b(world) -> SearchModel:
    return SearchModel(*world, params=SearchParams(reward_option="B"))


def _far_cell(m: SearchModel) -> int:
    """A searchable cell far from the test poses (north-east corner)."""
    c = m.target_cells
    return int(c[np.argmax(m.grid.centers_m[c, 0] + m.grid.centers_m[c, 1])])


def _steps(m: SearchModel, s: int, a: int, n: int, seed: int = 0) -> list[tuple[int, int, float, bool]]:
    np.random.seed(seed)  # numba's generator
    sk._seed_numba(seed)
    return [sk.jit_step(m.jit_data, np.int64(s), np.int64(a)) for _ in range(n)]


def test_encode_decode_roundtrip(model_a: SearchModel) -> None:
    m = model_a
    cell = _far_cell(m)
    s = m.encode(0.3, 1.2, 1.5, math.radians(90), cell)
    d = m.decode(s)
    assert d["x_m"] == pytest.approx(0.3) and d["y_m"] == pytest.approx(1.2) and d["z_m"] == 1.5
    assert d["yaw_rad"] == pytest.approx(math.radians(90)) and d["target_cell"] == cell
    assert d["done"] == 0 and d["seen"] == 0 and 0 <= s < 2**63


def test_kinematics_mean_and_noise(model_a: SearchModel) -> None:
    m = model_a
    s = m.encode(0.0, 1.0, 1.5, math.radians(90), _far_cell(m))  # facing north in open floor
    out = [m.decode(s2) for s2, *_ in _steps(m, s, sk.FORWARD, 400)]
    dx = np.array([o["x_m"] for o in out])
    dy = np.array([o["y_m"] for o in out]) - 1.0
    assert dy.mean() == pytest.approx(0.8, abs=0.04)  # v_x t_f
    assert dx.mean() == pytest.approx(0.0, abs=0.04)
    assert dx.std() == pytest.approx(math.hypot(0.2, 0.8 * math.radians(5)), rel=0.2)  # N(0, 0.2) + yaw noise
    yaw = [m.decode(s2)["yaw_rad"] for s2, *_ in _steps(m, s, sk.TURN_LEFT, 200)]
    assert np.median(yaw) == pytest.approx(math.radians(120))  # +v_psi t_f
    z = [m.decode(s2)["z_m"] for s2, *_ in _steps(m, s, sk.GO_UP, 20)]
    assert set(z) == {2.0}  # altitude exact
    z = [m.decode(s2)["z_m"] for s2, *_ in _steps(m, s, sk.GO_DOWN, 20)]
    assert set(z) == {1.0}


def test_reward_tables_are_the_papers() -> None:
    assert REWARDS["A"] == {"detect": 300, "new_cell": 60, "hit": -700, "out_of_zone": -600, "forward": -10,
                            "turn": -10, "up_down": -10, "hover": -10, "avoidance": 400}
    assert REWARDS["B"] == {"detect": 300, "new_cell": 60, "hit": -350, "out_of_zone": -600, "forward": -3,
                            "turn": -5, "up_down": -10, "hover": -50, "avoidance": 400}


def test_action_costs_a_vs_b(model_a: SearchModel, model_b: SearchModel) -> None:
    for m in (model_a, model_b):
        m.explored[:] = 1  # nothing left to explore: the reward is the action cost alone
    try:
        for m, costs in ((model_a, [-10, -10, -10, -10, -10, -10]), (model_b, [-3, -5, -5, -50, -10, -10])):
            s = m.encode(0.0, 1.0, 1.5, math.radians(90), _far_cell(m))
            for a, c in enumerate(costs):
                _s2, _o, r, t = _steps(m, s, a, 1)[0]
                assert (r, t) == (c, False)
    finally:
        model_a.explored[:] = 0
        model_b.explored[:] = 0


def test_new_cells_rewarded_once(model_a: SearchModel) -> None:
    m = model_a
    s = m.encode(0.0, 1.0, 1.5, math.radians(90), _far_cell(m))
    s2, o, r, t = _steps(m, s, sk.HOVER, 1)[0]
    assert not t and r > 0 and (r + 10) % 60 == 0 and (o >> 11) > 0  # new cells: +60 each, obs names one
    _s3, _o3, r3, _t = _steps(m, int(s2), sk.HOVER, 1, seed=1)[0]
    assert r3 <= r - 60 or r3 == -10  # the history's bitset: not paid twice for the same cells


def test_terminal_on_detection(model_a: SearchModel) -> None:
    m = model_a
    cell = m.grid.cell_id(0.5, 1.5)
    cx, cy = m.grid.cell_center(cell)  # the target's cell right under the UAV
    s = m.encode(cx, cy, 1.5, math.radians(90), cell)
    res = _steps(m, s, sk.HOVER, 200)
    det = [x for x in res if x[1] & 1]
    assert 0.85 < len(det) / len(res) <= 1.0  # p_d = 0.95 in the footprint
    for s2, _o, r, t in det:
        assert t and r >= 300 - 10 and m.decode(s2)["done"] == 1
    s2 = det[0][0]
    assert sk.jit_step(m.jit_data, s2, np.int64(0))[3] and m.heuristic(int(s2)) == 0.0


def test_collision_penalty_next_to_pillar(model_a: SearchModel, model_b: SearchModel) -> None:
    # pillar_sw: centre (-2.0, 2.5), 0.5 m square; 0.6 m south of it, facing north, Forward 0.8 m hits it
    for m, hit in ((model_a, -700), (model_b, -350)):
        s = m.encode(-2.0, 1.65, 1.5, math.radians(90), _far_cell(m))
        res = _steps(m, s, sk.FORWARD, 100)
        hits = [x for x in res if x[1] & 2]
        assert len(hits) > 80
        for _s2, _o, r, t in hits:
            assert t and r <= hit + 60 * 9 - 3
        s = m.encode(-2.0, 1.65, 1.5, math.radians(-90), _far_cell(m))  # facing away: free
        assert not any(x[1] & 2 for x in _steps(m, s, sk.FORWARD, 50))


def test_out_of_zone_and_legal(model_a: SearchModel, world) -> None:
    m = model_a
    top = m.encode(0.0, 1.0, 2.5, 0.0, _far_cell(m))
    legal = m.legal_actions(top)
    assert not legal[sk.GO_UP] and legal[sk.GO_DOWN] and legal[sk.FORWARD]
    s2, o, r, t = _steps(m, top, sk.GO_UP, 1)[0]
    assert s2 == top and o & 4 and r == -610 and not t
    zone = divided_zone(world[1], 0, 3)
    md = SearchModel(*world, params=SearchParams(zone_m=zone))
    s = md.encode(zone[2] - 0.3, 1.0, 1.5, 0.0, _far_cell(md))  # facing east, 0.3 m inside the border
    res = _steps(md, s, sk.FORWARD, 50)
    assert sum(1 for x in res if x[1] & 4) > 40 and all(x[0] == s for x in res if x[1] & 4)


def test_footprint_detection_geometry(model_a: SearchModel) -> None:
    m = model_a
    # 70 deg HFOV, 4:3 at z = 2 m: half-widths 2 tan 35 = 1.40 m across, 1.05 m along the body
    assert m.in_footprint(0, 0, 2.0, 0.0, 1.0, 1.35) and not m.in_footprint(0, 0, 2.0, 0.0, 1.1, 0.0)
    assert m.in_footprint(0, 0, 2.0, math.pi / 2, 1.35, 1.0)  # rotated with the yaw
    assert m.p_detect_at(2.0) == 0.95 and m.p_detect_at(4.0) < 0.95


def test_heuristic_finite_and_larger_near_unexplored(world) -> None:
    m = SearchModel(*world)
    m.explored[:] = 1
    open_cell = m.grid.cell_id(-4.5, 8.5)
    m.explored[open_cell] = 0
    m.refresh()
    cell = _far_cell(m)
    near = m.heuristic(m.encode(-4.5, 8.0, 1.5, 0.0, cell))
    far = m.heuristic(m.encode(4.0, -1.0, 1.5, 0.0, cell))
    assert np.all(np.isfinite(m.hfield)) and near > far > 0


def _policy(world, **kw) -> AbtPolicy:
    return AbtPolicy(*world, ActionSpeeds(), SearchParams(episodes_per_step=600, n_particles=300, **kw))


def test_policy_avoids_wall_and_prefers_unexplored(world) -> None:
    pol = _policy(world, seed=3)
    # facing the pillar at 0.6 m: Forward would hit it
    a = pol.decide(Pose(-2.0, 1.65, 1.5, math.radians(90)))
    assert a is not Action.FORWARD
    st = pol.statistics()
    assert st["episodes"] == 600 and st["nodes"] > 1 and st["depth"] >= 2 and st["value"] is not None
    # everything explored except the west: facing west the UAV flies on, facing east it does not (at the
    # mission's budget; Forward's lead over Hover is small, so over five seeds)
    g = world[1]
    for yaw, least, most in ((math.pi, 4, 5), (0.0, 0, 0)):
        forward = 0
        for seed in range(3, 8):
            pol = AbtPolicy(*world, ActionSpeeds(), SearchParams(episodes_per_step=2000, n_particles=300, seed=seed))
            pol.observe([c for c in range(g.n_cells) if g.centers_m[c, 0] > -3.0], False)
            forward += pol.decide(Pose(0.0, 1.0, 1.5, yaw)) is Action.FORWARD
        assert least <= forward <= most, (yaw, forward)


def test_policy_deterministic_per_seed(world) -> None:
    def run(seed: int) -> list[Action]:
        pol = _policy(world, seed=seed)
        sim = AbstractSearchSim(pol.model, Pose(0.0, -1.0, 1.5, math.radians(90)), (-4.0, 5.0), seed=seed)
        out = []
        for _ in range(6):
            a = pol.decide(sim.pose)
            found = sim.step(a)
            pol.observe(sim.explored, found)
            out.append(a)
        return out

    assert run(5) == run(5)


def test_peer_cells_remove_lambda(world) -> None:
    pol = _policy(world, seed=2, strategy="informed")
    pol.target_particles = np.repeat(pol.model.target_cells[:10], 100)  # 100 particles in each of 10 cells
    cells = [int(c) for c in pol.model.target_cells[:3]]
    removed = pol.apply_peer_cells(cells)
    assert removed == 270
    before_rest = 700
    in_cells = np.isin(pol.target_particles, cells).sum()
    # 30 survive of 300; the 270 replacements are drawn from the 730 survivors (30 / 730 of them there)
    assert in_cells == pytest.approx(30 + 270 * 30 / (before_rest + 30), abs=15)
    assert pol.target_particles.size == 1000
    ind = _policy(world, seed=2)
    assert ind.apply_peer_cells(cells) == 0  # independent: no peer information


def test_heuristic_discounts_turns_away_from_the_path(world) -> None:
    m = SearchModel(*world, params=SearchParams(reward_option="A"))
    x, y, z = 0.0, 1.0, 1.5
    near = np.linalg.norm(m.grid.centers_m - [x, y], axis=1) < 3.0
    m.set_explored(np.flatnonzero(near))  # explored surroundings: the path leads away from here
    m.refresh()
    i, j = (round((v - o) / m.lattice_m) // 2 for v, o in ((x, m.x0), (y, m.y0)))
    iz = int(np.argmin(np.abs(m.z_levels - z)))
    best = float(m.hdir[i, j, iz])
    assert np.isfinite(best)
    k = REWARDS["A"]["forward"] / (1.0 - m.discount)  # the step costs of the path and the continuation
    toward = m.heuristic(m.encode(x, y, z, best, _far_cell(m))) - k
    away = m.heuristic(m.encode(x, y, z, best + math.pi, _far_cell(m))) - k
    assert toward == pytest.approx(m.hfield[i, j, iz], rel=0.05)  # facing the path (5 deg yaw bins)
    # facing away: 180 deg less the pi/8 slack, at 30 deg per turn, each turn worth a factor gamma
    assert away == pytest.approx(m.hfield[i, j, iz] * m.discount ** ((math.pi - math.pi / 8) / math.radians(30.0)))


def test_heuristic_consistent_along_the_path(world) -> None:
    # open floor, the only unexplored cells 5 m north: one nominal Forward towards them keeps the value,
    # h(s) = c_F + gamma h(s'), so a deeper history is not worth less than the leaf's promise
    for option in ("A", "B"):
        m = SearchModel(*world, params=SearchParams(reward_option=option))
        c = m.grid.centers_m
        m.set_explored(np.flatnonzero(c[:, 1] < 6.0))
        m.refresh()
        cell = _far_cell(m)
        h0 = m.heuristic(m.encode(0.0, 0.0, 1.5, math.radians(90), cell))
        h1 = m.heuristic(m.encode(0.0, 0.8, 1.5, math.radians(90), cell))
        assert h0 == pytest.approx(REWARDS[option]["forward"] + m.discount * h1, rel=0.02)


def test_heuristic_field_prices_the_hit_risk(model_a: SearchModel) -> None:
    m = model_a
    c = m.clear_cm[::2, ::2, :] / 100.0 - m.uav_radius_m
    free = m.h_free
    # -ln(1 - P(|N(0, 0.2)| > c - r)): nil in the open, large where the drift reaches the safety radius
    assert m._h_risk[free & (c > 0.6)].max() < 1e-2
    assert m._h_risk[free & (c < 0.1)].min() > 0.5


def test_ranger_observation(model_a: SearchModel) -> None:
    m = model_a
    cell = _far_cell(m)
    ranges = lambda o: [(o >> (3 + 2 * k)) & 3 for k in range(4)]  # noqa: E731  front, left, back, right
    # open floor: every ranger reads "far" (bin 3)
    s = m.encode(0.0, 1.0, 1.5, math.radians(90), cell)
    assert all(ranges(o) == [3, 3, 3, 3] for _s2, o, _r, _t in _steps(m, s, sk.TURN_LEFT, 20))
    # facing the pillar 0.6 m north (its face at ~2.25 m): the front ranger reads near, the back one far
    s = m.encode(-2.0, 1.65, 1.5, math.radians(90), cell)
    out = [ranges(o) for _s2, o, _r, t in _steps(m, s, sk.TURN_LEFT, 200, seed=1) if not t]
    assert np.mean([r[0] < 3 for r in out]) > 0.5 and np.mean([r[2] == 3 for r in out]) > 0.9


def test_legal_forward_not_into_a_wall(model_a: SearchModel) -> None:
    m = model_a
    cell = _far_cell(m)
    into = m.legal_actions(m.encode(-2.0, 1.65, 1.5, math.radians(90), cell))  # nominal Forward hits the pillar
    away = m.legal_actions(m.encode(-2.0, 1.65, 1.5, math.radians(-90), cell))
    assert not into[sk.FORWARD] and into[sk.TURN_LEFT] and into[sk.HOVER]
    assert away[sk.FORWARD]


def test_the_tree_refuses_the_forwards_the_root_would_refuse(world) -> None:
    """Issue 12: facing the south wall (y = -2.5) from y = -1.0, Forward ends 0.7 m from it and its braking 0.49 m.
    The tree's own rule (r_hit 0.2 m, no braking) calls it legal; with the root's rule under sigma 0.2 m (0.7 m over
    the braked move, :meth:`AbtPolicy.uncertain_moves`) it is not, in every node, so the tree plans a turn instead of
    a Forward the next root refuses (seen: UAVs turning left and right in front of walls). Along the wall it stays
    legal, and the default comes back for a sure estimate."""
    pol = _policy(world, seed=3)
    m = pol.model
    facing_wall = m.encode(0.0, -1.0, 1.5, math.radians(-90), _far_cell(m))
    along = m.encode(0.0, -1.0, 1.5, 0.0, _far_cell(m))
    assert m.legal_actions(facing_wall)[sk.FORWARD]
    pol._tree_forward_margin(0.2)
    assert not m.legal_actions(facing_wall)[sk.FORWARD] and m.legal_actions(along)[sk.FORWARD]
    pol.decide(Pose(0.0, -1.0, 1.5, math.radians(-90)), pose_sigma_m=0.0)
    assert m.legal_actions(facing_wall)[sk.FORWARD]


def _lattice_index(m: SearchModel, x: float, y: float, z: float) -> tuple[int, int, int]:
    d = m.decode(m.encode(x, y, z, 0.0, _far_cell(m)))
    return (round((d["x_m"] - m.x0) / m.lattice_m), round((d["y_m"] - m.y0) / m.lattice_m),
            int(np.argmin(np.abs(m.z_levels - z))))


def test_level_clearance_equals_the_full_field(world) -> None:
    km = world[0]
    lc = LevelClearance(km, [0.5, 1.5, 2.5], cap_m=0.8)
    assert sorted(lc.layers) == [10, 30, 50] and lc.cap_m == pytest.approx(0.825)
    pts = np.array([[0.0, 6.0, 0.72], [-5.9, 6.0, 0.72], [0.0, 6.0, -1.0]])  # layer 14 is computed when asked
    np.testing.assert_array_equal(lc.at(pts), np.minimum(km.clearance_at(pts), lc.cap_m))
    assert sorted(lc.layers) == [10, 14, 30, 50]
    for k, lay in lc.layers.items():
        np.testing.assert_array_equal(lay, np.minimum(km.clearance_field_m[:, :, k], lc.cap_m))
    rng = np.random.default_rng(0)
    for _ in range(200):
        a = np.r_[rng.uniform(-6, 6), rng.uniform(-2.5, 10.5), 1.5]
        b = a + np.r_[rng.normal(0, 0.5, 2), 0.0]
        assert lc.segment_free(a, b, 0.2) == km.segment_free(a, b, radius_m=0.2)


def test_model_collision_at_least_as_conservative_as_its_radius(model_a: SearchModel, world) -> None:
    # a pose whose lattice point the model calls free is at least uav_radius_m from the known map: the clearance
    # is the least over the square of poses that snap onto the lattice point
    m, km = model_a, world[0]
    assert m.uav_radius_m == 0.2 and m.collision_margin_m == pytest.approx(0.05)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-6, 6, 20000), rng.uniform(-2.5, 10.5, 20000), np.full(20000, 1.5)])
    free = np.array([not m.blocked[_lattice_index(m, *p)] for p in pts])
    assert free.mean() > 0.5
    assert km.clearance_at(pts[free]).min() >= 0.2


def test_start_inside_the_margin_can_leave_it(model_a: SearchModel, world) -> None:
    # south wall of the north-east partition: face y = 4.9 for x < 2.8. At (2.5, 4.7) the lattice point is
    # inside the model's hit radius; only moves that get closer to the wall are hits
    m = model_a
    i, j, k = _lattice_index(m, 2.5, 4.7, 2.0)
    assert m.clear_cm[i, j, k] < 100 * m.uav_radius_m
    north = m.encode(2.5, 4.7, 2.0, math.radians(90), _far_cell(m))
    south = m.encode(2.5, 4.7, 2.0, math.radians(-90), _far_cell(m))
    assert all(x[3] and x[1] & 2 for x in _steps(m, north, sk.FORWARD, 50))  # into the wall: always a hit
    assert not any(x[1] & 2 for x in _steps(m, south, sk.FORWARD, 200))  # away from it: never
    hover = [x[1] & 2 != 0 for x in _steps(m, north, sk.HOVER, 400)]
    assert 0.1 < np.mean(hover) < 0.6  # hovering: a hit only when the drift goes towards the wall


def test_policy_not_stuck_in_front_of_a_wall(world) -> None:
    # issue 4, P2 seed 9: the reflex let the UAV stop at (2.54, 4.68), 2 m, facing the partition's south
    # wall; snapped to (2.5, 4.7) it was closer than the model's radius, every action from the root was a
    # hit (all -710), Forward won the tie and the reflex refused it for the remaining 415 steps
    km = world[0]
    pose = Pose(2.54, 4.68, 2.0, math.radians(88))
    assert km.segment_free((2.54, 4.68, 2.0), (2.54, 4.68, 2.0), radius_m=0.2)  # the simulator's reflex allows it
    pol = _policy(world, seed=9)
    a = pol.decide(pose)
    q = [v for v in pol.statistics()["q"] if v is not None]
    assert a is not Action.FORWARD and max(q) > REWARDS["A"]["hit"]
    sim = AbstractSearchSim(pol.model, pose, (4.5, 8.0), seed=9)
    for _ in range(20):
        sim.step(pol.decide(sim.pose))
        pol.observe(sim.explored, False)
    assert sim.blocked <= 1
    assert math.hypot(sim.pose.x_m - pose.x_m, sim.pose.y_m - pose.y_m) > 1.0


def test_heuristic_levels_joined_under_a_lintel(world) -> None:
    # only the north-east room is unexplored; its west door (x = 1, y 6.9..8.1) has a lintel at 2.1 m, so the
    # door is closed at 2.0 m and 2.5 m (for a 0.3 m radius): from just west of it, the best way in at 2.5 m is
    # two Go-downs
    m = SearchModel(*world, params=SearchParams(uav_radius_m=0.3))
    c = m.grid.centers_m
    m.explored[:] = 1
    m.explored[(c[:, 0] > 1.0) & (c[:, 1] > 5.0)] = 0
    m.refresh()
    free = m.h_free
    lo, hi = 2, 4  # levels 1.5 m and 2.5 m
    assert np.all(m.hfield[:, :, hi][free[:, :, hi] & free[:, :, lo]]
                  >= m.discount**2 * m.hfield[:, :, lo][free[:, :, hi] & free[:, :, lo]] * (1 - 1e-9))
    i, j = (round((v - o) / m.lattice_m) // 2 for v, o in ((0.3, m.x0), (7.5, m.y0)))
    assert not free[round((1.0 - m.x0) / m.lattice_m) // 2, j, hi] and free[i, j, hi]
    assert m.hfield[i, j, hi] == pytest.approx(m.discount**2 * m.hfield[i, j, lo])


def test_moves_unsafe_under_the_estimates_uncertainty_are_illegal_at_the_root(world) -> None:
    """Issue 12: the planner knows its pose is uncertain. Facing the south wall (y = -2.5) from 1.5 m, Forward ends
    0.7 m from it and its braking (0.21 m at 0.8 m/s and 1.5 m/s^2) 0.49 m: legal for a sure estimate, illegal when
    2 sigma would carry it inside d_c (0.3 m). A UAV already that close may still fly along the wall or away from
    it, never closer."""
    pol = _policy(world, seed=3)
    facing_wall = Pose(0.0, -1.0, 1.5, math.radians(-90))
    forward = SEARCH_ACTIONS.index(Action.FORWARD)
    assert not pol.uncertain_moves(facing_wall, 0.0).any()
    assert not pol.uncertain_moves(facing_wall, 0.05)[forward]  # d_c + 0.1 m = 0.4 m < 0.49 m
    assert pol.uncertain_moves(facing_wall, 0.15)[forward]  # 0.6 m: beyond the move's end (0.7 m), not its braking
    unsafe = pol.uncertain_moves(facing_wall, 0.2)  # d_c + 0.4 m = 0.7 m > 0.49 m
    assert unsafe[forward] and unsafe.sum() == 1  # turns, Hover, Up and Down stay legal
    for seed in range(3, 6):
        pol = _policy(world, seed=seed)
        assert pol.decide(facing_wall, pose_sigma_m=0.2) is not Action.FORWARD
        assert pol.statistics()["forbidden"] == ["forward"]
    along = Pose(0.0, -2.15, 1.5, 0.0)  # 0.35 m from the wall, facing east
    assert not pol.uncertain_moves(along, 0.3)[forward]
    assert pol.uncertain_moves(Pose(0.0, -2.0, 1.5, math.radians(-90)), 0.3)[forward]


def test_a_forward_past_a_pillar_under_the_ceiling_is_illegal_when_uncertain(world) -> None:
    """Seen (scenario one, seed 3): at 2.59 m, 0.41 m below the 3 m ceiling, an estimate 0.36 m uncertain (0.5 m
    off) flew a Forward 0.7 m past pillar_sw's corner and met the pillar. The 3-D clearance there is the ceiling's,
    so the root rule asked for no more than 0.4 m; on the horizontal clearance it asks for d_c + 2 sigma."""
    pol = _policy(world, seed=3)
    forward = SEARCH_ACTIONS.index(Action.FORWARD)
    towards_the_pillar = Pose(-1.80, 1.20, 2.59, math.radians(41))
    assert pol.uncertain_moves(towards_the_pillar, 0.356)[forward]
    assert not pol.uncertain_moves(towards_the_pillar, 0.05)[forward]
    assert not pol.uncertain_moves(Pose(-1.80, 1.20, 2.59, math.radians(-90)), 0.356)[forward]  # away from it


def test_params_of_the_default_config_are_the_params_defaults(tmp_path: Path) -> None:
    (tmp_path / "c.toml").write_text("")
    cfg = load_config(tmp_path / "c.toml")
    params = SearchParams.from_config(cfg)
    assert params.time_budget_s == cfg.planner.time_budget_s  # 0.5 * t_f: realtime; a lockstep mission drops it
    assert dataclasses.replace(params, time_budget_s=None) == SearchParams()


def test_params_refuse_divided_without_a_zone() -> None:
    with pytest.raises(ValueError, match="zone_m"):
        SearchParams(strategy="divided")


def test_a_climb_into_a_lintel_is_illegal_under_an_uncertain_estimate(world) -> None:
    """In the west door of the north-east room (x = 1, y 6.9..8.1, lintel at 2.1 m) at 1.8 m: Go-up (to 2.3 m
    and its braking) enters the lintel's layer, Go-down does not; each altitude's own clearance decides."""
    pol = _policy(world, seed=3)
    in_door = Pose(1.0, 7.5, 1.8, 0.0)
    unsafe = pol.uncertain_moves(in_door, 0.05)
    assert unsafe[SEARCH_ACTIONS.index(Action.GO_UP)]
    assert not unsafe[SEARCH_ACTIONS.index(Action.GO_DOWN)]
    assert not pol.uncertain_moves(Pose(1.0, 7.5, 1.2, 0.0), 0.05)[SEARCH_ACTIONS.index(Action.GO_UP)]


def test_a_descent_onto_a_wall_top_in_the_current_voxel_layer_is_illegal() -> None:
    """Scenario two's office wall (y 8.4..8.6, top at 2.5 m). Seen (seed 5013): a UAV at 2.49 m, in the wall's top
    voxel layer, its estimate 0.65 m south of the wall with sigma 0.28 m, descended onto the wall. The disc at its
    altitude already met the wall top, so the old check found nothing new; the wall's top is new below it."""
    sc = load_scenario(ROOT / "scenarios" / "scenario_two.toml")
    pol = AbtPolicy(KnownMap(sc), ExplorationGrid(sc), ActionSpeeds(), SearchParams(episodes_per_step=50))
    down = SEARCH_ACTIONS.index(Action.GO_DOWN)
    for z_m in (2.47, 2.49, 2.6):  # in the top layer, and above the wall
        assert pol.uncertain_moves(Pose(6.4, 7.75, z_m, math.radians(84)), 0.28)[down], z_m
        assert not pol.uncertain_moves(Pose(6.4, 7.75, z_m, math.radians(84)), 0.05)[down], z_m
    beside = Pose(6.4, 8.15, 1.5, 0.0)  # 0.25 m from the wall's face, below its top: the wall spans the descent
    assert not pol.uncertain_moves(beside, 0.3)[down]
    assert not pol.uncertain_moves(beside, 0.3)[SEARCH_ACTIONS.index(Action.GO_UP)]


@pytest.fixture(scope="module")
def scenario_two_policy() -> AbtPolicy:
    sc = load_scenario(ROOT / "scenarios" / "scenario_two.toml")
    return AbtPolicy(KnownMap(sc), ExplorationGrid(sc), ActionSpeeds(), SearchParams(episodes_per_step=200))


def test_a_uav_may_not_hold_beside_a_door_jamb(scenario_two_policy) -> None:
    """Seen (scenario two, seed 9106, uav2): a Go-up decided 0.37 m from door_east's jamb (x = 7.8 m) by an estimate
    0.03 m off (sigma 0.05 m); over that second and the next the airframe crept 0.3 m east and met the jamb. A hold
    there is unsafe (d_c + 2 sigma + the creep is 0.55 m), no Forward is legal (it heads past the jamb), so the UAV
    escapes west, away from it. In the open it holds; an estimate that has not converged may hold and look around."""
    pol = scenario_two_policy
    at_jamb = Pose(7.43, 2.91, 2.3, math.radians(75))
    assert pol.unsafe_hold(at_jamb, 0.05)
    assert not pol.unsafe_hold(at_jamb, 0.4)
    assert not pol.unsafe_hold(Pose(0.0, 0.0, 2.0, 0.0), 0.1)
    assert not pol.unsafe_hold(at_jamb, 0.0)  # no uncertainty given: the rule is off, as the moves' is
    action = pol.decide(at_jamb, pose_sigma_m=0.05)
    assert action is Action.GO_LEFT  # at 75 deg, left is west
    st = pol.statistics()
    assert st["escape"] and st["forbidden"] == [a.value for a in SEARCH_ACTIONS]
    clear = pol.horizontal
    here = float(clear.at(np.array([[at_jamb.x_m, at_jamb.y_m, at_jamb.z_m]]))[0])
    end = apply_action(at_jamb, action, pol.speeds)
    assert float(clear.at(np.array([[end.x_m, end.y_m, end.z_m]]))[0]) > here + 0.2


def test_the_tree_knows_where_the_uav_may_not_hold(scenario_two_policy) -> None:
    """The hold rule in the tree (:meth:`SearchModel.set_hold_margin`): 0.3 m from door_east's jamb the turns,
    Go-up and Go-down are illegal and, Forward being illegal there too, Hover is the node's one action; in the door's
    opening as close to the jamb but facing through the door, Forward is the one action; in the door's middle (0.8 m
    from each jamb) every action is legal. Off (0), the mask is the model's own."""
    m = scenario_two_policy.model

    def legal(x_m: float, y_m: float, yaw_deg: float) -> list[Action]:
        out = np.zeros(len(SEARCH_ACTIONS), bool)
        m.jit_legal(m.jit_data, m.encode(x_m, y_m, 2.0, math.radians(yaw_deg), int(m.target_cells[0])), out)
        return [a for a, ok in zip(SEARCH_ACTIONS, out, strict=True) if ok]

    m.set_hold_margin(0.0)
    assert legal(7.5, 2.75, 75) == [a for a in SEARCH_ACTIONS if a is not Action.FORWARD]
    m.set_hold_margin(0.55)
    assert legal(7.5, 2.75, 75) == [Action.HOVER]
    assert legal(7.5, 2.95, 90) == [Action.FORWARD]
    assert legal(7.0, 2.95, 90) == list(SEARCH_ACTIONS)
    m.set_hold_margin(0.0)


def test_a_uav_in_a_door_opening_flies_on_through_it(scenario_two_policy) -> None:
    """In door_west's opening, 0.3 m from its west jamb and facing north: it may not hold there, and Forward, which
    does not get closer to the jamb, is the only legal action: the UAV flies through instead of hovering in it."""
    pol = scenario_two_policy
    in_door = Pose(-7.5, 2.95, 2.0, math.radians(90))
    assert pol.unsafe_hold(in_door, 0.05)
    assert not pol.uncertain_moves(in_door, 0.05)[SEARCH_ACTIONS.index(Action.FORWARD)]
    assert pol.decide(in_door, pose_sigma_m=0.05) is Action.FORWARD
    assert not pol.statistics()["escape"]


def test_the_motion_the_uav_carries_into_a_move_counts_at_the_root(world) -> None:
    """Seen (scenario two, seed 9105): a Go-up chosen at 2.09 m while flying north at 1.06 m/s towards door_main
    (lintel at 2.4 m, 1.15 m ahead); 0.5 m on, at 2.5 m, the UAV met the lintel. With the stop it carries (0.45 m
    on) the climb's disc meets the lintel and the climb is illegal. A Forward starts from the reference's lead:
    0.3 m ahead of a UAV facing a wall, a Forward that is legal from the UAV itself is not."""
    sc = load_scenario(ROOT / "scenarios" / "scenario_two.toml")
    pol = AbtPolicy(KnownMap(sc), ExplorationGrid(sc), ActionSpeeds(), SearchParams(episodes_per_step=50))
    up = SEARCH_ACTIONS.index(Action.GO_UP)
    towards_door = Pose(0.27, 1.75, 2.09, math.radians(90))
    assert not pol.uncertain_moves(towards_door, 0.3)[up]
    assert not pol.uncertain_moves(towards_door, 0.3, CarriedMotion((0.0, 0.0), (0.0, 0.05)))[up]
    assert pol.uncertain_moves(towards_door, 0.3, CarriedMotion((0.0, 0.25), (0.0, 0.45)))[up]
    pol = _policy(world, seed=3)
    forward = SEARCH_ACTIONS.index(Action.FORWARD)
    facing_wall = Pose(0.0, -1.0, 1.5, math.radians(-90))  # the south wall 1.5 m ahead
    assert not pol.uncertain_moves(facing_wall, 0.05)[forward]
    assert pol.uncertain_moves(facing_wall, 0.05, CarriedMotion((0.0, -0.3), (0.0, -0.5)))[forward]
    assert not pol.uncertain_moves(facing_wall, 0.05, CarriedMotion((0.0, 0.3), (0.0, 0.5)))[forward]  # behind
