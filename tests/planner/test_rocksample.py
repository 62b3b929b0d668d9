"""RockSample(7,8) model: transitions, rewards, legal actions, sensor, heuristic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.planner.problems import rocksample as rs


@pytest.fixture(scope="module")
def model() -> rs.RockSample:
    return rs.RockSample()


def test_map_layout(model: rs.RockSample) -> None:
    assert (model.rows, model.cols, model.n_rocks, model.n_actions) == (7, 7, 8, 13)
    assert model.start == (3, 0)
    assert model.rocks == [(0, 1), (1, 5), (2, 2), (2, 3), (3, 6), (5, 0), (5, 3), (6, 2)]


def test_moves_exit_and_illegal(model: rs.RockSample) -> None:
    s = model.encode(3, 0, 0b1010_0101)
    for fn in (model.step, lambda s, a, rng: rs.jit_step(model.jit_data, s, a)):
        rng = np.random.default_rng(0)
        s2, o, r, t = fn(s, rs.EAST, rng)
        assert model.decode(s2) == (3, 1, 0b1010_0101, 0) and (o, r, t) == (rs.NONE, 0.0, False)
        s2, o, r, t = fn(s, rs.WEST, rng)  # off the map: stay, -100
        assert s2 == s and r == -100.0 and not t
        s2, _, r, _ = fn(model.encode(0, 3, 0), rs.NORTH, rng)
        assert r == -100.0 and model.decode(s2)[:2] == (0, 3)
        s2, _, r, _ = fn(model.encode(6, 3, 0), rs.SOUTH, rng)
        assert model.decode(s2)[:2] == (6, 3) and r == -100.0
        s2, o, r, t = fn(model.encode(4, 6, 0), rs.EAST, rng)  # exit east
        assert (s2, r, t) == (rs.TERMINAL, 10.0, True)
        s2, o, r, t = fn(s, rs.SAMPLE, rng)  # no rock at the start cell
        assert s2 == s and r == -100.0


def test_sample_rewards(model: rs.RockSample) -> None:
    rng = np.random.default_rng(0)
    good = model.encode(0, 1, 0b0000_0001)  # on rock 0, which is good
    s2, _, r, _ = model.step(good, rs.SAMPLE, rng)
    assert r == 10.0
    _, _, g, sampled = model.decode(s2)
    assert g & 1 == 0 and sampled & 1 == 1
    _, _, r2, _ = model.step(s2, rs.SAMPLE, rng)  # already sampled: illegal
    assert r2 == -100.0
    bad = model.encode(0, 1, 0)
    assert model.step(bad, rs.SAMPLE, rng)[2] == -10.0
    assert rs.jit_step(model.jit_data, bad, rs.SAMPLE)[2] == -10.0
    assert rs.jit_step(model.jit_data, good, rs.SAMPLE)[:3] == (s2, rs.NONE, 10.0)


def test_legal_actions(model: rs.RockSample) -> None:
    s = model.encode(3, 0, 0xFF)
    legal = model.legal_actions(s)
    assert rs.WEST not in legal and rs.SAMPLE not in legal and rs.EAST in legal
    assert [rs.CHECK + i in legal for i in range(8)] == [True] * 8
    on_rock = model.encode(0, 1, 0, sampled=0b10)
    legal = model.legal_actions(on_rock)
    assert rs.NORTH not in legal and rs.SAMPLE in legal and rs.CHECK + 1 not in legal
    done = model.encode(0, 1, 0, sampled=0b01)
    assert rs.SAMPLE not in model.legal_actions(done)
    for st in (s, on_rock, done, model.encode(6, 6, 3)):
        mask = np.zeros(13, np.bool_)
        rs.jit_legal(model.jit_data, st, mask)
        assert np.flatnonzero(mask).tolist() == model.legal_actions(st)


def test_sensor_accuracy(model: rs.RockSample) -> None:
    # rock 4 at (3, 6); from (3, 0) the distance is 6, accuracy (1 + 2^(-6/20)) / 2
    expected = 0.5 * (1 + 2 ** (-6 / 20))
    assert model.eff[3 * 7 + 0, 4] == pytest.approx(expected)
    assert model.eff[0 * 7 + 0, 0] == pytest.approx(0.5 * (1 + 2 ** (-1 / 20)))
    s = model.encode(3, 0, 1 << 4)
    rng = np.random.default_rng(1)
    n = 20000
    py_good = sum(model.step(s, rs.CHECK + 4, rng)[1] == rs.GOOD for _ in range(n)) / n
    jit_obs = np.array([rs.jit_step(model.jit_data, s, rs.CHECK + 4)[1] for _ in range(n)])
    assert py_good == pytest.approx(expected, abs=0.015)
    assert np.mean(jit_obs == rs.GOOD) == pytest.approx(expected, abs=0.015)
    bad = model.encode(3, 0, 0)
    assert np.mean([model.step(bad, rs.CHECK + 4, rng)[1] == rs.BAD for _ in range(n)]) == pytest.approx(
        expected, abs=0.015)


def test_mdp_heuristic(model: rs.RockSample) -> None:
    g = model.discount
    # no good rocks: walk east and exit; from column c the exit is 7 - c moves away
    assert model.heuristic(model.encode(3, 0, 0)) == pytest.approx(10 * g**6)
    assert model.heuristic(model.encode(2, 6, 0)) == pytest.approx(10.0)
    # only rock 4 at (3, 6) good, standing on it: sample (+10) then exit (one move)
    assert model.heuristic(model.encode(3, 6, 1 << 4)) == pytest.approx(10 + g * 10)
    # only rock 0 at (0, 1) good, from (3, 0): 4 moves, sample, then 6 moves east to exit
    best = g**4 * 10 + g**5 * g**5 * 10
    assert model.heuristic(model.encode(3, 0, 1)) == pytest.approx(best)
    assert rs.jit_heuristic(model.jit_data, model.encode(3, 0, 1)) == pytest.approx(best)
    assert model.heuristic(rs.TERMINAL) == 0.0
    assert math.isfinite(model.vtab.max())


def test_cell_penalty_change() -> None:
    m = rs.RockSample()
    before = m.heuristic(m.encode(3, 0, 0))
    ch = m.set_cell_penalty([(3, 1)], -20.0)
    s = m.encode(3, 0, 0)
    assert rs.jit_step(m.jit_data, s, rs.EAST)[2] == -20.0  # compiled code sees the in-place change
    assert m.step(s, rs.EAST, np.random.default_rng(0))[2] == -20.0
    assert m.heuristic(s) < before  # detour now
    assert ch.predicate(m.encode(3, 1, 5)) and not ch.predicate(s)
    assert ch.heuristic_predicate(s)
