"""Confidence intervals of an experiment's figures: Wilson for a success rate, bootstrap for medians.

Wilson score interval of a rate of k successes in n trials, z the normal quantile of the confidence::

    centre = (k + z^2 / 2) / (n + z^2),   half = z / (n + z^2) * sqrt(k (n - k) / n + z^2 / 4)

It stays inside [0, 1] and is not empty at k = 0 or k = n, where the normal approximation's is (Wilson 1927;
Brown, Cai and DasGupta 2001 recommend it for the n of a campaign, tens of runs).

Bootstrap: the percentile interval of a statistic over ``resamples`` resamples with replacement (Efron and
Tibshirani 1993, ch. 13), drawn from ``numpy.random.default_rng(seed)``, so the same seed gives the same
interval. The relative reduction of one median against another, ``1 - median(other) / median(baseline)``,
resamples the two samples independently of each other: a run that found the target in one configuration may
not have in the other, so the runs of a seed are not pairs.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "CONFIDENCE",
    "Interval",
    "bootstrap_median_interval",
    "bootstrap_reduction_interval",
    "wilson_interval",
]

#: Confidence level of every interval of a report.
CONFIDENCE = 0.95
#: Bootstrap resamples per interval.
BOOTSTRAP_RESAMPLES = 10_000


@dataclass(frozen=True)
class Interval:
    """A confidence interval [low, high]."""

    low: float
    high: float


def _z(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence {confidence!r}: must lie in (0, 1)")
    return statistics.NormalDist().inv_cdf(0.5 + confidence / 2.0)


def wilson_interval(successes: int, trials: int, confidence: float = CONFIDENCE) -> Interval:
    """Wilson score interval of a success rate.

    Parameters
    ----------
    successes : int
        k, 0 <= k <= n.
    trials : int
        n, at least 1.
    confidence : float
        Confidence level in (0, 1).

    Returns
    -------
    Interval
        Of the rate k / n, within [0, 1].

    Raises
    ------
    ValueError
        For n < 1, k outside 0 .. n, or a confidence outside (0, 1).
    """
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"{successes} successes in {trials} trials: need 0 <= successes <= trials, trials >= 1")
    z = _z(confidence)
    z2, k, n = z * z, successes, trials
    centre = (k + z2 / 2.0) / (n + z2)
    half = z / (n + z2) * math.sqrt(k * (n - k) / n + z2 / 4.0)
    return Interval(max(0.0, centre - half), min(1.0, centre + half))


def _resampled_medians(values: Sequence[float], rng: np.random.Generator, resamples: int) -> np.ndarray:
    """The medians of ``resamples`` resamples of ``values`` with replacement, shape (resamples,)."""
    data = np.asarray(values, dtype=float)
    if data.ndim != 1 or data.size == 0:
        raise ValueError("the bootstrap needs at least one value")
    return np.median(data[rng.integers(0, data.size, size=(resamples, data.size))], axis=1)


def _percentiles(samples: np.ndarray, confidence: float) -> Interval:
    _z(confidence)  # checks the level
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(samples, [tail, 100.0 - tail])
    return Interval(float(low), float(high))


def bootstrap_median_interval(values: Sequence[float], seed: int, resamples: int = BOOTSTRAP_RESAMPLES,
                              confidence: float = CONFIDENCE) -> Interval:
    """Percentile bootstrap interval of the median.

    Parameters
    ----------
    values : sequence of float
        The sample (e.g. the times to find of a configuration's runs that found the target).
    seed : int
        Seeds the resampling.
    resamples : int
        Bootstrap resamples.
    confidence : float
        Confidence level in (0, 1).

    Returns
    -------
    Interval
        Of the median.

    Raises
    ------
    ValueError
        For an empty sample or a confidence outside (0, 1).
    """
    return _percentiles(_resampled_medians(values, np.random.default_rng(seed), resamples), confidence)


def bootstrap_reduction_interval(baseline: Sequence[float], other: Sequence[float], seed: int,
                                 resamples: int = BOOTSTRAP_RESAMPLES, confidence: float = CONFIDENCE) -> Interval:
    """Percentile bootstrap interval of ``1 - median(other) / median(baseline)``, the two resampled apart.

    Parameters
    ----------
    baseline, other : sequence of float
        The two samples (e.g. the times to find of 2 UAVs, and of 3); the baseline's median must be > 0.
    seed : int
        Seeds the resampling (one generator, the baseline's resamples drawn first).
    resamples : int
        Bootstrap resamples.
    confidence : float
        Confidence level in (0, 1).

    Returns
    -------
    Interval
        Of the relative reduction: 0.23 is "a 23 % shorter median than the baseline's".

    Raises
    ------
    ValueError
        For an empty sample, a baseline with a median <= 0 in some resample, or a confidence outside (0, 1).
    """
    rng = np.random.default_rng(seed)
    base = _resampled_medians(baseline, rng, resamples)
    if np.any(base <= 0.0):
        raise ValueError("the baseline's median must be > 0")
    return _percentiles(1.0 - _resampled_medians(other, rng, resamples) / base, confidence)
