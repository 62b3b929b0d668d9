"""Whether the estimate still agrees with the map (companion.localisation.consistency)."""

from __future__ import annotations

from companion.localisation import RangerInnovation
from companion.localisation.consistency import MapAgreement

NAMES = ("forward", "back", "left", "right", "up", "down")


def _set(*status: str) -> tuple[RangerInnovation, ...]:
    """Six innovations with the given statuses for the horizontal beams ('max' for a max-range reading)."""
    out = [RangerInnovation(n, 1.0, 1.0, 0.0, 0.01, 0.0, s if s != "max" else "max_no_info")
           for n, s in zip(NAMES, status, strict=False)]
    out += [RangerInnovation(n, 1.0, 1.0, 0.0, 0.01, 0.0, "gated") for n in NAMES[len(out):]]  # up, down: ignored
    return tuple(out)


def test_an_estimate_the_rangers_agree_with_is_not_doubtful() -> None:
    a = MapAgreement(window_s=2.0, max_rejected=0.5, min_hits=8)
    for k in range(20):  # a third rejected (furniture, a peer): still fine
        a.add(0.1 * k, _set("used", "used", "gated" if k % 3 == 0 else "used", "max"))
    assert a.hits == 60 and not a.doubtful


def test_most_hits_rejected_makes_it_doubtful_until_they_agree_again() -> None:
    a = MapAgreement(window_s=2.0, max_rejected=0.5, min_hits=8)
    for k in range(10):  # a wrong relocalisation: the walls are not where the estimate says
        a.add(0.1 * k, _set("gated", "edge", "unmodelled", "used"))
    assert a.doubtful and a.rejected_fraction == 0.75
    for k in range(10, 40):  # relocalised: 2 s of agreeing readings empty the window of the bad ones
        a.add(0.1 * k, _set("used", "used", "used", "max"))
    assert not a.doubtful and a.rejected_fraction == 0.0


def test_open_space_gives_no_verdict() -> None:
    a = MapAgreement(window_s=2.0, max_rejected=0.5, min_hits=8)
    for k in range(20):  # almost nothing in range, and that rejected
        a.add(0.1 * k, _set("max", "max", "gated" if k % 4 == 0 else "max", "max"))
    assert a.hits == 5 and a.rejected_fraction == 1.0 and not a.doubtful
