"""Confidence intervals: Wilson against published values, the bootstrap reproducible with its seed."""

from __future__ import annotations

import numpy as np
import pytest

from sitl_harness.stats import (
    Interval,
    bootstrap_median_interval,
    bootstrap_reduction_interval,
    wilson_interval,
)


# Newcombe (1998), "Two-sided confidence intervals for the single proportion", Statistics in Medicine 17,
# Table I, method 3 (the score interval without continuity correction), 95 %; and 8 / 10, the textbook example.
@pytest.mark.parametrize(("k", "n", "low", "high"), [
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718),
    (8, 10, 0.4902, 0.9433),
])
def test_wilson_interval_on_known_values(k: int, n: int, low: float, high: float) -> None:
    ci = wilson_interval(k, n)
    assert ci.low == pytest.approx(low, abs=1e-4) and ci.high == pytest.approx(high, abs=1e-4)


def test_wilson_interval_narrows_with_confidence_and_refuses_nonsense() -> None:
    wide, narrow = wilson_interval(20, 40, 0.99), wilson_interval(20, 40, 0.80)
    assert wide.low < narrow.low < 0.5 < narrow.high < wide.high
    for k, n in ((5, 4), (-1, 4), (0, 0)):
        with pytest.raises(ValueError, match="trials"):
            wilson_interval(k, n)
    with pytest.raises(ValueError, match="confidence"):
        wilson_interval(1, 2, 1.0)


def test_bootstrap_of_the_median_is_reproducible_with_its_seed() -> None:
    times = list(np.random.default_rng(1).exponential(60.0, size=40))  # a campaign's times to find, say
    first = bootstrap_median_interval(times, seed=7)
    assert bootstrap_median_interval(times, seed=7) == first
    # the seed is what draws the resamples (with 10,000 of them the bounds are order statistics that seldom move)
    few = [bootstrap_median_interval(times, seed=seed, resamples=50) for seed in (7, 7, 8)]
    assert few[0] == few[1] != few[2]
    assert first.low <= float(np.median(times)) <= first.high
    assert min(times) <= first.low < first.high <= max(times)
    assert bootstrap_median_interval([4.0] * 5, seed=0) == Interval(4.0, 4.0)
    with pytest.raises(ValueError, match="at least one value"):
        bootstrap_median_interval([], seed=0)


def test_bootstrap_of_a_reduction_of_medians() -> None:
    assert bootstrap_reduction_interval([100.0] * 6, [77.0] * 6, seed=0) == Interval(pytest.approx(0.23),
                                                                                     pytest.approx(0.23))
    baseline, other = [80.0, 95.0, 100.0, 105.0, 130.0], [60.0, 70.0, 77.0, 85.0, 99.0]
    ci = bootstrap_reduction_interval(baseline, other, seed=3)
    assert ci == bootstrap_reduction_interval(baseline, other, seed=3)
    assert ci.low < 0.23 < ci.high
    with pytest.raises(ValueError, match="baseline's median"):
        bootstrap_reduction_interval([0.0, 0.0], [1.0], seed=0)
