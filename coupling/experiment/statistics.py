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


def headroom_share(
    decoupled: Sequence[float], coupled: Sequence[float], exact: Sequence[float]
) -> dict:
    """How much of the decoupled planner's headroom the coupled one takes, paired by
    position (seeds): with ``d``, ``c`` the medians of ``100 (x - e) / e`` of the
    ``decoupled`` and ``coupled`` costs against the ``exact`` predictor's, ``share = (d -
    c) / d`` (1: all of it, 0: none; None when ``d`` is 0), with its 95 % percentile
    bootstrap interval over the pairs (None under ``MIN_PAIRS_FOR_INTERVAL`` pairs)."""
    d_costs, c_costs, e_costs = (
        np.asarray(v, dtype=np.float64) for v in (decoupled, coupled, exact)
    )
    scale = np.maximum(np.abs(e_costs), 1e-12)
    gap_d, gap_c = 100.0 * (d_costs - e_costs) / scale, 100.0 * (c_costs - e_costs) / scale

    def share(rows: np.ndarray) -> float:
        headroom = np.median(gap_d[rows])
        return float((headroom - np.median(gap_c[rows])) / headroom) if headroom else np.nan

    everyone = np.arange(len(gap_d))
    interval = None
    if len(gap_d) >= MIN_PAIRS_FOR_INTERVAL:
        rng = np.random.default_rng(BOOTSTRAP_SEED)
        resampled = rng.integers(0, len(gap_d), size=(BOOTSTRAP_RESAMPLES, len(gap_d)))
        shares = np.array([share(rows) for rows in resampled])
        shares = shares[np.isfinite(shares)]
        if shares.size:
            interval = [float(v) for v in np.percentile(shares, [2.5, 97.5])]
    value = share(everyone)
    return {
        "pairs": len(gap_d),
        "headroom_pct": float(np.median(gap_d)),
        "share": None if not np.isfinite(value) else value,
        "ci95": interval,
    }
