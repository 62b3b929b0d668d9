"""The replay guard: sliding sequence window per sender and stale timestamps."""

from __future__ import annotations

import pytest

from companion.mesh_link import MeshDecodeError, ReplayGuard, ShareMessage


def msg(sender: int, seq: int, t_s: float = 100.0) -> ShareMessage:
    return ShareMessage(sender_id=sender, sequence=seq, timestamp_s=t_s)


def reason(guard: ReplayGuard, m: ShareMessage, now_s: float = 100.0) -> str:
    with pytest.raises(MeshDecodeError) as err:
        guard.accept(m, now_s)
    return err.value.reason


def test_in_order_and_out_of_order_within_window() -> None:
    g = ReplayGuard(window=64)
    for seq in (10, 12, 11, 13, 9):
        g.accept(msg(1, seq), 100.0)
    assert g.highest(1) == 13
    assert reason(g, msg(1, 11)) == "duplicate"
    assert reason(g, msg(1, 13)) == "duplicate"


def test_replay_of_an_old_sequence_rejected() -> None:
    g = ReplayGuard(window=64)
    g.accept(msg(1, 5), 100.0)
    g.accept(msg(1, 5 + 64), 100.0)
    assert reason(g, msg(1, 5)) == "replayed"  # below the window
    assert reason(g, msg(1, 4)) == "replayed"  # never seen, but too old to tell
    g.accept(msg(1, 6), 100.0)  # the oldest in the window (69 - 63), unseen: accepted
    assert reason(g, msg(1, 6)) == "duplicate"


def test_big_jump_clears_the_window() -> None:
    g = ReplayGuard(window=8)
    for seq in range(8):
        g.accept(msg(0, seq), 100.0)
    g.accept(msg(0, 1000), 100.0)
    g.accept(msg(0, 999), 100.0)
    assert reason(g, msg(0, 1000)) == "duplicate"
    assert reason(g, msg(0, 7)) == "replayed"


def test_senders_are_independent() -> None:
    g = ReplayGuard()
    g.accept(msg(1, 50), 100.0)
    g.accept(msg(2, 1), 100.0)
    assert reason(g, msg(1, 50)) == "duplicate"
    g.forget(1)
    g.accept(msg(1, 50), 100.0)


def test_stale_rejected_and_not_recorded() -> None:
    g = ReplayGuard(max_age_s=5.0)
    assert reason(g, msg(1, 1, t_s=94.9), now_s=100.0) == "stale"
    assert g.highest(1) is None
    g.accept(msg(1, 1, t_s=95.0), 100.0)  # exactly max_age old: fresh
    g.accept(msg(1, 2, t_s=101.0), 100.0)  # ahead of the receiver within the skew allowed (1 s): accepted
    assert reason(g, msg(1, 3, t_s=101.1), now_s=100.0) == "future"  # an earlier, longer mission's
    assert g.highest(1) == 2
    assert ReplayGuard(max_age_s=None).accept(msg(1, 1, t_s=0.0), 1e6).sequence == 1


def test_bad_parameters() -> None:
    with pytest.raises(ValueError):
        ReplayGuard(window=0)
    with pytest.raises(ValueError):
        ReplayGuard(max_age_s=0.0)
