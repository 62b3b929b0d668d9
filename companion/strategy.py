"""The team strategies of the paper's Experiment Two: one home for their names (config, planner, harness)."""

from __future__ import annotations

from enum import StrEnum

__all__ = ["STRATEGIES", "Strategy"]


class Strategy(StrEnum):
    """How a team shares the search (a ``str``: configurations and results keep the plain names).

    INDEPENDENT: every UAV searches the whole hall on its own; DIVIDED: each searches its own zone of the hall;
    INFORMED: each searches the whole hall and takes its peers' explored cells and detections into its belief.
    """

    INDEPENDENT = "independent"
    DIVIDED = "divided"
    INFORMED = "informed"


#: The strategies' names, in the paper's order.
STRATEGIES: tuple[str, ...] = tuple(s.value for s in Strategy)
