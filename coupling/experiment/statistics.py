"""The statistics every experiment summary uses: means and medians that are None over no
values, and the paired comparison of two controllers over the seeds both ran (median of
the relative differences with a percentile-bootstrap interval)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
MIN_PAIRS_FOR_INTERVAL = 10
"""Below this many pairs no interval is given: a bootstrap over a handful of seeds
resamples the same few values and its "95 %" means nothing."""


def mean(values: Sequence[float]) -> float | None:
    """The mean, None for no values."""
    return float(np.mean(values)) if len(values) else None


def median(values: Sequence[float]) -> float | None:
    """The median, None for no values."""
    return float(np.median(values)) if len(values) else None


def paired_differences(ours: Sequence[float], theirs: Sequence[float]) -> dict:
    """``ours`` against ``theirs``, paired by position: the median over pairs of the relative
    difference ``100 (a - b) / b`` with its 95 % percentile bootstrap interval
    (``BOOTSTRAP_RESAMPLES`` resamples of the pairs from a fixed seed: the same numbers every
    time; None with fewer than ``MIN_PAIRS_FOR_INTERVAL`` pairs), the mean, and how often
    ``ours`` is lower (wins), equal (ties) and higher (losses)."""
    a = np.asarray(ours, dtype=np.float64)
    b = np.asarray(theirs, dtype=np.float64)
    relative = 100.0 * (a - b) / np.maximum(np.abs(b), 1e-12)
    interval = None
    if len(relative) >= MIN_PAIRS_FOR_INTERVAL:
        rng = np.random.default_rng(BOOTSTRAP_SEED)
        resampled = rng.integers(0, len(relative), size=(BOOTSTRAP_RESAMPLES, len(relative)))
        low, high = np.percentile(np.median(relative[resampled], axis=1), [2.5, 97.5])
        interval = [float(low), float(high)]
    return {
        "pairs": len(relative),
        "median_pct": float(np.median(relative)),
        "ci95_pct": interval,
        "mean_pct": float(np.mean(relative)),
        "wins": int(np.sum(a < b)),
        "ties": int(np.sum(a == b)),
        "losses": int(np.sum(a > b)),
    }
