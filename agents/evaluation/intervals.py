"""Aggregates over training seeds: the interquartile mean and its bootstrap confidence interval,
in the manner of rliable (Agarwal et al., 2021, "Deep RL at the edge of the statistical
precipice"; docs/metrics.md, "Over seeds").

**(E13)** IQM(x) = the mean of the middle 50 % of the n values: ``scipy.stats.trim_mean(x,
0.25)``, which cuts floor(n / 4) values at each end (for n = 5: the mean of the middle 3; for
n < 4 nothing is cut and it is the mean). rliable computes it the same way.

**(E14)** 95 % CI: the percentile bootstrap over seeds. Draw n seeds with replacement from the
n, B = 2000 times, take the IQM of each draw, and report the 2.5 % and 97.5 % quantiles of the B
values. One family is one rliable "task", so its stratified bootstrap is this one. With 5 seeds
the interval is wide; it says how far the seeds alone move the IQM, not a property of the
policy class.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.stats import trim_mean

IQM_CUT = 0.25
"""Fraction cut at each end by the interquartile mean (E13)."""
BOOTSTRAP_RESAMPLES = 2000
"""B of Eq. (E14)."""
CONFIDENCE = 0.95
"""Coverage of the interval of Eq. (E14)."""


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean, Eq. (E13); ValueError for no values or a non-finite one."""
    x = np.asarray(values, dtype=float)
    if x.size == 0 or not np.isfinite(x).all():
        raise ValueError(f"iqm needs at least one value, all finite; got {list(x)}")
    return float(trim_mean(x, IQM_CUT))


def bootstrap_interval(
    values: Sequence[float],
    resamples: int = BOOTSTRAP_RESAMPLES,
    confidence: float = CONFIDENCE,
    rng: np.random.Generator | None = None,
) -> tuple[float, float]:
    """Percentile-bootstrap interval of the IQM over seeds, Eq. (E14).

    Args:
        values: one value per seed.
        resamples: B, >= 1.
        confidence: coverage in (0, 1).
        rng: the draws' only source (default ``numpy.random.default_rng(0)``, so a table is
            reproduced exactly).
    """
    x = np.asarray(values, dtype=float)
    iqm(x)  # same checks
    if not (0.0 < confidence < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if int(resamples) < 1:
        raise ValueError(f"resamples must be >= 1, got {resamples!r}")
    rng = np.random.default_rng(0) if rng is None else rng
    draws = x[rng.integers(0, x.size, size=(int(resamples), x.size))]
    stats = trim_mean(draws, IQM_CUT, axis=1)
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(stats, [tail, 1.0 - tail])
    return float(low), float(high)
