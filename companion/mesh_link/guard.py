"""Replay and staleness protection of received messages.

Each sender's sequence numbers pass a sliding window like IPsec's anti-replay window (RFC 4303,
Sec. 3.4.3): the guard keeps the highest sequence accepted from the sender and a bitmap of the
``window`` sequences at and below it. A message is accepted when its sequence is above the highest, or
within the window and not yet seen; it is a *duplicate* when within the window and already seen, and
*replayed* when below the window. Out-of-order delivery within the window is accepted.

A message is *stale* when its timestamp (the sender's mission time) is more than ``max_age_s`` older
than the receiver's clock, and from the *future* when it is more than ``max_ahead_s`` ahead of it (a
recording of a longer mission, or a sender whose clock is not the team's); this needs a common mission time
base for the team (the lockstep clock in simulation, a synchronised mission start otherwise), ``max_ahead_s``
being the skew allowed between the team's clocks. The guard is fed authenticated messages only (after
:func:`~companion.mesh_link.codec.decode`), so a forger cannot advance a sender's window.

A restarted sender must not start its sequence below the numbers it sent before, or its messages are
taken for replays until it overtakes them; :class:`~companion.mesh_link.link.MeshLink` starts its
sequence from the wall clock (microseconds: 64 bits never wrap) for that reason.
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.mesh_link.codec import DecodeReason, MeshDecodeError, ShareMessage

__all__ = ["ReplayGuard"]


@dataclass
class _Window:
    highest: int
    seen: int  # bit k: sequence highest - k was accepted


class ReplayGuard:
    """Per-sender sliding sequence window and timestamp age check.

    Parameters
    ----------
    window : int
        Sequences remembered below the highest accepted one (the window width), >= 1.
    max_age_s : float or None
        Reject messages whose timestamp is more than this older than ``now_s``, s; ``None``: no age check.
    max_ahead_s : float or None
        Reject messages whose timestamp is more than this ahead of ``now_s``, s; ``None``: no check.
    """

    def __init__(self, *, window: int = 64, max_age_s: float | None = 5.0, max_ahead_s: float | None = 1.0) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        if max_age_s is not None and not max_age_s > 0:
            raise ValueError(f"max_age_s must be > 0 or None, got {max_age_s}")
        if max_ahead_s is not None and not max_ahead_s >= 0:
            raise ValueError(f"max_ahead_s must be >= 0 or None, got {max_ahead_s}")
        self.max_ahead_s = max_ahead_s
        self.window = int(window)
        self.max_age_s = max_age_s
        self._mask = (1 << self.window) - 1
        self._senders: dict[int, _Window] = {}

    def check(self, message: ShareMessage, now_s: float) -> None:
        """Raise if ``message`` is stale, a duplicate or a replay; do not record it.

        Parameters
        ----------
        message : ShareMessage
            An authenticated message.
        now_s : float
            Receiver's mission time, s.

        Raises
        ------
        MeshDecodeError
            With reason ``stale``, ``future``, ``duplicate`` or ``replayed``.
        """
        if self.max_ahead_s is not None and message.timestamp_s - now_s > self.max_ahead_s:
            raise MeshDecodeError(
                DecodeReason.FUTURE,
                f"sender {message.sender_id} timestamp {message.timestamp_s:.3f} s is "
                f"{message.timestamp_s - now_s:.3f} s ahead (> {self.max_ahead_s} s)",
            )
        if self.max_age_s is not None and now_s - message.timestamp_s > self.max_age_s:
            raise MeshDecodeError(
                DecodeReason.STALE,
                f"sender {message.sender_id} timestamp {message.timestamp_s:.3f} s is "
                f"{now_s - message.timestamp_s:.3f} s old (> {self.max_age_s} s)",
            )
        w = self._senders.get(message.sender_id)
        if w is None or message.sequence > w.highest:
            return
        back = w.highest - message.sequence
        if back >= self.window:
            raise MeshDecodeError(
                DecodeReason.REPLAYED,
                f"sender {message.sender_id} sequence {message.sequence} is below the window "
                f"(highest {w.highest}, width {self.window})",
            )
        if w.seen >> back & 1:
            raise MeshDecodeError(
                DecodeReason.DUPLICATE, f"sender {message.sender_id} sequence {message.sequence} already received")

    def record(self, message: ShareMessage) -> None:
        """Record ``message``'s sequence as received (after :meth:`check` passed)."""
        seq = message.sequence
        w = self._senders.get(message.sender_id)
        if w is None:
            self._senders[message.sender_id] = _Window(seq, 1)
        elif seq > w.highest:
            w.seen = ((w.seen << (seq - w.highest)) | 1) & self._mask if seq - w.highest < self.window else 1
            w.highest = seq
        else:
            w.seen |= 1 << (w.highest - seq)

    def accept(self, message: ShareMessage, now_s: float) -> ShareMessage:
        """:meth:`check` then :meth:`record`; return ``message``.

        Raises
        ------
        MeshDecodeError
            With reason ``stale``, ``future``, ``duplicate`` or ``replayed`` (the message is then not recorded).
        """
        self.check(message, now_s)
        self.record(message)
        return message

    def highest(self, sender_id: int) -> int | None:
        """Highest sequence accepted from ``sender_id`` (``None``: none yet)."""
        w = self._senders.get(sender_id)
        return None if w is None else w.highest

    def forget(self, sender_id: int) -> None:
        """Drop the window of ``sender_id`` (its next message is accepted whatever its sequence)."""
        self._senders.pop(sender_id, None)
