"""Behaviour of the generic ABT solver (compiled path on RockSample, Python path on Tiger)."""

from __future__ import annotations

import time

import numba
import numpy as np
import pytest

from companion.planner.abt import ABTSolver, CompiledModel, Model, core, tree
from companion.planner.abt.solver import release_free_memory
from companion.planner.problems import rocksample as rs
from companion.planner.problems.tiger import LISTEN, OPEN_RIGHT, Tiger


@pytest.fixture(scope="module")
def model() -> rs.RockSample:
    return rs.RockSample()


def make(model, seed=0, **kw) -> ABTSolver:
    kw.setdefault("ucb_c", 5.0)
    kw.setdefault("min_particles", 500)
    return ABTSolver(model, seed=seed, **kw)


def live_entries(t: tree.Tree):
    """Yield (start, length) of every live sequence."""
    for seq in range(int(t.meta[tree.N_SEQS])):
        ln = int(t.s_len[seq])
        if ln:
            yield int(t.s_start[seq]), ln, float(t.s_leafv[seq])


def recomputed_mean_stats(t: tree.Tree, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """``n(b,a)`` and ``R(b,a)`` of the mean estimator recomputed from the histories."""
    nn = int(t.meta[tree.N_NODES])
    n = np.zeros((nn, t.an_n.shape[1]), np.int64)
    r = np.zeros((nn, t.an_n.shape[1]))
    for st, ln, leafv in live_entries(t):
        g = leafv
        for i in range(ln - 2, -1, -1):
            e = st + i
            g = t.e_reward[e] + gamma * g
            n[t.e_node[e], t.e_action[e]] += 1
            r[t.e_node[e], t.e_action[e]] += g
    return n, r


def test_protocols(model) -> None:
    assert isinstance(model, CompiledModel) and isinstance(model, Model)
    assert isinstance(Tiger(), Model) and not isinstance(Tiger(), CompiledModel)


def test_ucb_tries_untried_first(model) -> None:
    s = make(model)
    legal = s.legal_root_actions()
    s.improve(episodes=len(legal))
    visits = s.action_visits()
    assert np.all(visits[legal] == 1) and visits.sum() == len(legal)
    # on a hand-made node: an untried legal action beats any tried one, then UCB1
    t = tree.allocate_tree(3, 4, 16, 4, 4)
    t.meta[tree.N_NODES] = 1
    t.legal[0] = [True, True, False]
    t.an_n[0] = [10, 0, 0]
    t.an_r[0] = [1000.0, 0, 0]
    assert core.select_action(t, 0, 0.95, 1.0) == 1
    t.an_n[0] = [10, 40, 0]
    t.an_r[0] = [50.0, 240.0, 0]  # Q = 5 and 6
    c = 5.0
    ucb = [5 + c * np.sqrt(np.log(50) / 10), 6 + c * np.sqrt(np.log(50) / 40)]
    assert core.select_action(t, 0, 0.95, c) == int(np.argmax(ucb)) == 0
    assert core.select_action(t, 0, 0.95, 0.1) == 1


def test_determinism(model) -> None:
    def run(seed):
        s = make(model, seed=seed)
        s.improve(episodes=1500)
        a = s.best_action()
        s.update(a, rs.NONE if a < rs.CHECK else rs.GOOD)
        s.improve(episodes=1500)
        return s

    a, b, c = run(3), run(3), run(4)
    assert a.best_action() == b.best_action()
    assert np.array_equal(a.tree.an_n, b.tree.an_n) and np.array_equal(a.tree.an_r, b.tree.an_r)
    assert a.statistics()["nodes"] == b.statistics()["nodes"]
    assert not np.array_equal(a.tree.an_n[0], c.tree.an_n[0])


def test_reroot_keeps_subtree_and_tops_up(model) -> None:
    s = make(model, min_particles=800)
    s.improve(episodes=4000)
    t = s.tree
    a = rs.CHECK + 4  # check rock 4: two observation children, each holding part of the particles
    child = tree.hash_get(t, 0, a, rs.GOOD)
    assert child > 0
    old_row = t.an_n[child].copy()
    old_q = t.an_r[child] / np.maximum(t.an_n[child], 1)
    old_particles = int(t.nd_np[child])
    _new_id, counts = core.subtree_map(t, child)
    assert s.update(a, rs.GOOD)
    t2 = s.tree
    assert s.statistics()["nodes"] == counts[0]
    assert np.array_equal(t2.an_n[0], old_row)
    q2 = t2.an_r[0] / np.maximum(t2.an_n[0], 1)
    assert np.allclose(q2, old_q)
    assert old_particles < 800 <= s.statistics()["particles"]
    # every particle is consistent with the belief: start cell, nothing sampled
    assert all(model.decode(x)[:2] == (3, 0) and model.decode(x)[3] == 0 for x in s.root_states())
    # the particle filter favours states where rock 4 is good (sensor accuracy about 0.9 here)
    frac_good = np.mean([(model.decode(x)[2] >> 4) & 1 for x in s.root_states()])
    assert frac_good > 0.7
    # an observation never simulated starts a fresh tree from the particle filter
    s.improve(episodes=500)
    s2 = make(model, min_particles=300)
    assert not s2.update(rs.CHECK + 1, 12345) and s2.belief_lost


def test_pruning_bounds_memory(model) -> None:
    s = make(model, min_particles=300)
    rng = np.random.default_rng(5)
    state = model.sample_initial(rng)
    mem, ratios = [], []
    for _ in range(25):
        s.improve(episodes=1500)
        before = s.statistics()["nodes"]
        a = s.best_action()
        state, o, _r, term = model.step(state, a, rng)
        if term:
            break
        s.update(a, o)
        ratios.append(s.statistics()["nodes"] / before)
        mem.append(s.memory_bytes())
    assert len(mem) >= 5
    assert max(ratios) < 1.0  # every re-root dropped the unreachable part
    assert max(mem) < 3 * mem[0] + (4 << 20)  # no growth with the number of steps
    n, r = recomputed_mean_stats(s.tree, s.gamma)
    nn = s.statistics()["nodes"]
    assert np.array_equal(n, s.tree.an_n[:nn]) and np.allclose(r, s.tree.an_r[:nn])


def test_max_estimator_is_consistent(model) -> None:
    s = make(model, estimator="max")
    s.improve(episodes=3000)
    s.update(rs.EAST, rs.NONE)
    s.improve(episodes=1000)
    t, g = s.tree, s.gamma
    nn = int(t.meta[tree.N_NODES])
    rew = np.zeros((nn, t.an_n.shape[1]))  # R(b,a): immediate rewards of the live entries
    for st, ln, _leafv in live_entries(t):
        for e in range(st, st + ln - 1):
            rew[t.e_node[e], t.e_action[e]] += t.e_reward[e]
    v = np.zeros(nn)
    for b in range(nn - 1, -1, -1):  # children have larger ids
        ok = (t.an_n[b] > 0) & t.legal[b]
        if ok.any():
            c = np.zeros(t.an_n.shape[1])
            kids = np.flatnonzero(t.nd_parent[:nn] == b)
            for k in kids:
                c[t.nd_action[k]] += t.nd_nin[k] * v[k]
            # S(b,a) = R(b,a) + gamma C(b,a)
            assert np.allclose(t.an_r[b, ok], rew[b, ok] + g * c[ok], rtol=1e-9, atol=1e-6)
            v[b] = np.max(t.an_r[b, ok] / t.an_n[b, ok])
        else:
            v[b] = t.nd_hsum[b] / t.nd_hn[b] if t.nd_hn[b] else 0.0
    assert np.allclose(v, t.nd_v[:nn])


def _warm_up_repair(model: rs.RockSample, estimator: str) -> None:
    """Compile the repair path once so that the timing below measures the repair, not numba."""
    s = make(model, seed=9, estimator=estimator, min_particles=50)
    s.improve(episodes=50)
    s.apply_changes(states=[model.encode(3, 1, 0)], heuristic_states=[model.encode(3, 0, 0)])


def test_change_repair_matches_rebuild() -> None:
    """Max estimator: the repaired tree's root values match a rebuild; the stale tree's do not."""
    episodes = 20000
    changed = rs.RockSample()
    _warm_up_repair(changed, "max")
    stale = make(changed, seed=1, estimator="max")
    stale.improve(episodes=episodes)
    repaired = make(changed, seed=1, estimator="max")
    repaired.improve(episodes=episodes)
    # before the change EAST is a contender (the max estimator's root values lie within about 1)
    assert stale.action_visits()[rs.EAST] >= 500
    ch = changed.set_cell_penalty([(3, 1)], -20.0)  # entering the cell east of the start costs 20
    report = repaired.apply_changes(predicate=ch.predicate, heuristic_predicate=ch.heuristic_predicate)
    t0 = time.perf_counter()
    rebuilt = make(changed, seed=2, estimator="max")
    steps0 = rebuilt.statistics()["model_steps"]
    rebuilt.improve(episodes=episodes)
    rebuild_s = time.perf_counter() - t0
    rebuild_steps = rebuilt.statistics()["model_steps"] - steps0
    other = make(changed, seed=3, estimator="max")  # a second rebuild: how far two rebuilds lie apart
    other.improve(episodes=episodes)
    qr, qb, qo, qs = (x.action_values() for x in (repaired, rebuilt, other, stale))
    assert qr[rs.EAST] < qs[rs.EAST] - 10  # the penalty reached the root
    assert repaired.best_action() != rs.EAST and rebuilt.best_action() != rs.EAST
    both = (repaired.action_visits() >= 200) & (rebuilt.action_visits() >= 200) & (other.action_visits() >= 200)
    assert both.sum() >= 6
    # the repaired tree is as close to a rebuild as two rebuilds are to each other (the max estimator's
    # values of the contenders lie within about 2 between independent trees)
    assert np.median(np.abs(qr[both] - qb[both])) < 0.5
    assert np.max(np.abs(qr[both] - qb[both])) < np.max(np.abs(qo[both] - qb[both])) + 0.5
    # only the touched histories were repaired, at a fraction of the cost of a rebuild
    assert 0 < report.repaired_histories < 0.5 * report.total_histories
    assert report.model_steps < 0.5 * rebuild_steps
    assert report.seconds < rebuild_s


def test_change_repair_is_exact_for_mean_estimator() -> None:
    """Mean estimator: after a repair, the statistics equal those recomputed from the histories."""
    m = rs.RockSample()
    _warm_up_repair(m, "mean")
    s = make(m, seed=1)
    s.improve(episodes=5000)
    s.update(rs.EAST, rs.NONE)
    s.improve(episodes=3000)
    q_before = s.action_values()
    ch = m.set_cell_penalty([(3, 2), (2, 1)], -20.0)
    report = s.apply_changes(predicate=ch.predicate, heuristic_predicate=ch.heuristic_predicate)
    assert 0 < report.repaired_histories < report.total_histories
    n, r = recomputed_mean_stats(s.tree, s.gamma)
    nn = s.statistics()["nodes"]
    assert np.array_equal(n, s.tree.an_n[:nn]) and np.allclose(r, s.tree.an_r[:nn])
    assert s.action_values()[rs.EAST] < q_before[rs.EAST] - 5
    s.improve(episodes=1000)  # the repaired tree keeps working
    # deleting the start states of some particles removes them with their histories
    n_before = s.statistics()["particles"]
    victims = set(s.root_states()[:50])
    s.apply_changes(deleted_states=victims)
    assert s.statistics()["particles"] < n_before
    assert not victims & set(s.root_states())
    n, r = recomputed_mean_stats(s.tree, s.gamma)
    nn = s.statistics()["nodes"]
    assert np.array_equal(n, s.tree.an_n[:nn]) and np.allclose(r, s.tree.an_r[:nn])
    # the in-place re-root of a repaired tree (rewritten sequences lie at the end, out of order) keeps
    # every history and statistic of the subtree
    a = s.best_action()
    obs = rs.NONE if a < rs.CHECK else rs.GOOD
    child = tree.hash_get(s.tree, 0, a, obs)
    kept_row, kept_np = s.tree.an_n[child].copy(), int(s.tree.nd_np[child])
    assert s.update(a, obs)
    t = s.tree
    n, r = recomputed_mean_stats(t, s.gamma)
    nn = s.statistics()["nodes"]
    assert np.array_equal(n, t.an_n[:nn]) and np.allclose(r, t.an_r[:nn])
    assert np.array_equal(t.an_n[0], kept_row) and int(t.nd_np[0]) >= kept_np
    per_node = np.bincount([t.e_node[st + i] for st, ln, _ in live_entries(t) for i in range(ln)], minlength=nn)
    assert np.array_equal(per_node, t.nd_np[:nn])


def test_tiger_python_model_listens_then_opens() -> None:
    s = ABTSolver(Tiger(), seed=0, ucb_c=30.0, min_particles=300)
    assert not s.compiled
    for i, obs in enumerate(("hear-left", "hear-left", "hear-left")):
        s.improve(episodes=2000)
        if i < 2:  # belief 0.5, then 0.85: listening is clearly better
            assert s.best_action() == LISTEN
        s.update(LISTEN, obs)
    s.improve(episodes=2000)
    assert s.best_action() == OPEN_RIGHT  # belief 0.995 after three consistent observations
    assert set(s.root_states()) <= {"tiger-left", "tiger-right"}
    assert np.mean([x == "tiger-left" for x in s.root_states()]) > 0.95
    # same seed, same tree on the Python path as well
    a = ABTSolver(Tiger(), seed=4, ucb_c=30.0, min_particles=100)
    b = ABTSolver(Tiger(), seed=4, ucb_c=30.0, min_particles=100)
    a.improve(episodes=500)
    b.improve(episodes=500)
    assert np.array_equal(a.tree.an_r, b.tree.an_r)


def test_time_budget_and_statistics(model) -> None:
    s = make(model)
    s.improve(episodes=10)
    t0 = time.perf_counter()
    n = s.improve(time_s=0.2)
    el = time.perf_counter() - t0
    assert 0.2 <= el < 0.5 and n > 1000
    st = s.statistics()
    assert st["episodes_per_s"] > 0 and st["tree_bytes"] > 0 and st["particles"] >= 500
    assert st["nodes"] <= st["episodes"] + 1


def test_short_rocksample_run_positive(model) -> None:
    rng = np.random.default_rng(11)
    total = 0.0
    for run in range(2):
        state = model.sample_initial(rng)
        s = make(model, seed=run, min_particles=1000)
        ret, disc = 0.0, 1.0
        for _ in range(60):
            s.improve(episodes=3000)
            a = s.best_action()
            state, o, r, term = model.step(state, a, rng)
            ret += disc * r
            disc *= model.discount
            if term:
                break
            s.update(a, o)
        total += ret
    assert total / 2 > 5.0


class _TigerWithGenerator(Tiger):
    """Tiger whose particle generator is used when the particle filter finds nothing."""

    calls = 0

    def generate_particles(self, action, observation, n, rng):
        type(self).calls += 1
        return ["tiger-left"] * n


def test_particle_generator_fallback() -> None:
    s = ABTSolver(_TigerWithGenerator(), seed=1, ucb_c=30.0, min_particles=50)
    s.improve(episodes=200)
    assert not s.update(LISTEN, "a sound never simulated")
    assert _TigerWithGenerator.calls == 1 and not s.belief_lost
    assert s.root_states() == ["tiger-left"] * 50
    s.improve(episodes=300)
    assert s.best_action() == OPEN_RIGHT


def test_core_is_compiled_for_function_types(model) -> None:
    """The model enters by signature, so the core is cacheable and shared by models of one data type."""
    s = make(model, min_particles=50)
    s.improve(episodes=50)
    other = make(rs.RockSample(discount=0.9), min_particles=50)
    other.improve(episodes=50)
    dt = core.data_type(model.jit_data)
    assert core.entry("run_episodes", dt) is core.entry("run_episodes", core.data_type(other.model.jit_data))
    for sig in core.run_episodes.signatures:
        assert not any(isinstance(a, numba.types.Dispatcher) for a in sig)
    assert core.run_episodes._cache is not None and core.run_episodes._can_compile


def test_child_table_and_memory_release(model) -> None:
    s = make(model, min_particles=100)
    s.improve(episodes=2000)
    t = s.tree
    nn = int(t.meta[tree.N_NODES])
    for n in range(1, nn):  # every child is found under its own (parent, action, observation)
        assert tree.hash_get(t, int(t.nd_parent[n]), int(t.nd_action[n]), int(t.nd_obs[n])) == n
    assert tree.hash_get(t, 0, rs.CHECK, 12345) == -1
    assert isinstance(release_free_memory(), bool)
