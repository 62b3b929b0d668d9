"""Lockstep commit bookkeeping."""

from sitl_harness.clock import Lockstep


def test_time_waits_for_every_participant() -> None:
    ls = Lockstep(2, dt_s=0.004)
    assert ls.limit() == 0
    ls.commit(0, 1.0, seq=1, now_tick=0)
    assert ls.limit() == 0  # uav1 has not committed
    ls.commit(1, 0.5, seq=1, now_tick=0)
    assert ls.limit() == 125
    assert [d.uav for d in ls.completed(125)] == [1]
    assert ls.completed(125) == []
    assert not ls.accepts_input(0, 125) and ls.accepts_input(1, 125)


def test_duplicate_commit_is_not_counted_twice() -> None:
    ls = Lockstep(1, dt_s=0.004)
    assert ls.commit(0, 1.0, seq=7, now_tick=0) == 250
    assert ls.commit(0, 1.0, seq=7, now_tick=0) == 250
    ls.completed(250)
    assert ls.commit(0, 1.0, seq=7, now_tick=250) == 250  # a late retransmit of a finished step
    assert ls.commit(0, 1.0, seq=8, now_tick=250) == 500


def test_silent_participant_is_dropped_and_can_rejoin() -> None:
    ls = Lockstep(2, dt_s=0.004, step_timeout_s=2.0, join_timeout_s=5.0)
    ls.commit(0, 1.0, seq=1, now_tick=0)
    assert ls.check_timeouts(0, wall_s=0.0) == []
    assert ls.check_timeouts(0, wall_s=4.0) == []  # join time-out is longer
    assert ls.check_timeouts(0, wall_s=5.5) == [1]
    assert ls.limit() == 250
    ls.commit(1, 1.0, seq=1, now_tick=300)  # rejoins from now
    assert ls.deadline[1] == 550


def test_a_companion_whose_heartbeats_stopped_is_dropped_at_once() -> None:
    ls = Lockstep(2, 0.004, step_timeout_s=60.0)
    ls.commit(0, 0.1, 1, 0)
    ls.commit(1, 0.1, 1, 0)
    ls.completed(25)
    assert ls.check_timeouts(25, wall_s=1.0, gone=[False, False]) == []
    assert ls.check_timeouts(25, wall_s=1.1, gone=[False, True]) == [1]  # long before the 60 s time-out
    assert ls.active == [True, False]


def test_the_join_time_out_counts_from_ready_and_drops_and_rejoins_are_kept() -> None:
    ls = Lockstep(2, 0.004, step_timeout_s=2.0, join_timeout_s=5.0)
    ls.commit(0, 1.0, seq=1, now_tick=0)
    # uav1's companion is still building its planner (not heard): the clock waits for it, however long
    assert ls.check_timeouts(0, wall_s=0.0, ready=[True, False]) == []
    assert ls.check_timeouts(0, wall_s=100.0, ready=[True, False]) == []
    assert ls.check_timeouts(0, wall_s=101.0, ready=[True, True]) == []  # ready: its join time-out starts
    assert ls.check_timeouts(0, wall_s=105.5, ready=[True, True]) == []
    assert ls.check_timeouts(0, wall_s=106.5, ready=[True, True]) == [1]
    assert ls.drops == [(1, 0)] and ls.rejoins == []
    ls.commit(1, 1.0, seq=1, now_tick=100)
    assert ls.rejoins == [(1, 100)]
