"""Whether the estimate still agrees with the map: the share of the rangers' hits the EKF rejects.

The EKF's covariance says how uncertain the estimate is *if its model holds*; after a wrong relocalisation or a
slide through open space it can be metres off with a sigma of 0.2 m (seen in scenario two: 2-10 m off, sigma
0.2-0.5 m, before most of the collisions that were not the reflex's). What does not lie is the readings
themselves: while the estimate is right, the horizontal beams that hit something agree with the map and the
filter uses them (at most a third rejected over 2 s in the missions looked at, furniture and peers included);
once it is wrong, most of them disagree (0.5-1.0 rejected, for as long as it stays wrong). Over the last
``window_s`` of ranger sets::

    rejected = #(gated, edge, unmodelled) / #(used, gated, edge, unmodelled)     (horizontal beams)

and the estimate is *doubtful* while ``rejected > max_rejected`` with at least ``min_hits`` hits in the window
(open space says nothing). The mission then lets the planner move only where the rangers themselves see room
(:meth:`companion.mission.Mission._guard`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

from companion.localisation.ekf import RangerInnovation

__all__ = ["MapAgreement"]

_HITS = frozenset({"used", "gated", "edge", "unmodelled"})
_REJECTED = frozenset({"gated", "edge", "unmodelled"})
_HORIZONTAL = 4  # forward, back, left, right: the first four of the ranger table


class MapAgreement:
    """How many of the horizontal rangers' hits the EKF rejected over the last ``window_s``.

    Parameters
    ----------
    window_s : float
        Length of the window, s.
    max_rejected : float
        Doubtful above this share of rejected hits (0-1).
    min_hits : int
        Fewer hits in the window: no verdict (not doubtful).
    """

    def __init__(self, window_s: float = 2.0, max_rejected: float = 0.5, min_hits: int = 8) -> None:
        self.window_s = window_s
        self.max_rejected = max_rejected
        self.min_hits = min_hits
        self._sets: deque[tuple[float, int, int]] = deque()  # (t_s, hits, rejected)
        self._hits = self._rejected = 0

    def add(self, t_s: float, innovations: Sequence[RangerInnovation | None]) -> None:
        """Count one update's horizontal readings (its innovations, in the order of the ranger table)."""
        status = [i.status for i in innovations[:_HORIZONTAL] if i is not None]
        hits = sum(s in _HITS for s in status)
        rejected = sum(s in _REJECTED for s in status)
        self._sets.append((float(t_s), hits, rejected))
        self._hits += hits
        self._rejected += rejected
        while self._sets and self._sets[0][0] <= t_s - self.window_s:
            _, h, r = self._sets.popleft()
            self._hits -= h
            self._rejected -= r

    @property
    def hits(self) -> int:
        """Horizontal hits in the window."""
        return self._hits

    @property
    def rejected_fraction(self) -> float:
        """Share of them the EKF rejected (0 with none)."""
        return self._rejected / self._hits if self._hits else 0.0

    @property
    def doubtful(self) -> bool:
        """True while the window holds enough hits and too many of them disagree with the map."""
        return self._hits >= self.min_hits and self.rejected_fraction > self.max_rejected
