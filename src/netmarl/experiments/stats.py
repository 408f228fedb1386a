"""Statistics for curves and tables: trailing moving averages, the interquartile mean (IQM) and
percentile-bootstrap confidence intervals over runs (the rliable recipe, Agarwal et al. 2021,
implemented here with numpy).

All functions take 1-D arrays of per-run (or per-episode) values and ignore nothing: NaNs must be
dropped by the caller.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["moving_average", "moving_std", "iqm", "bootstrap_ci", "Aggregate", "aggregate",
           "subsample_indices"]

#: fixed seed of every bootstrap, so reports are reproducible
BOOTSTRAP_SEED = 0
BOOTSTRAP_REPS = 5000


def moving_average(values: np.ndarray, window: int = 100) -> np.ndarray:
    """Trailing mean over the last ``window`` values, ``[E] -> [E]``.

    Like the reference notebook's ``pandas.Series.rolling(window).mean()``, except that the first
    ``window - 1`` points average the values so far (``min_periods=1``) instead of being NaN, so
    short runs still have a curve.

    Example:
        >>> moving_average(np.array([1.0, 2.0, 3.0, 4.0]), window=2).tolist()
        [1.0, 1.5, 2.5, 3.5]
    """
    x = np.asarray(values, dtype=float)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    csum = np.concatenate([[0.0], np.cumsum(x)])
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - window, 0)
    return (csum[idx] - csum[lo]) / (idx - lo)


def moving_std(values: np.ndarray, window: int = 100) -> np.ndarray:
    """Trailing population std over the last ``window`` values (``min_periods=1``), ``[E]``."""
    x = np.asarray(values, dtype=float)
    mean = moving_average(x, window)
    mean_sq = moving_average(x * x, window)
    return np.sqrt(np.maximum(mean_sq - mean ** 2, 0.0))


def _iqm_rows(samples: np.ndarray) -> np.ndarray:
    """IQM of every row of ``samples`` ``[R, n] -> [R]``."""
    n = samples.shape[1]
    k = n // 4  # scipy.stats.trim_mean(x, 0.25) cuts floor(0.25 n) values from each end
    ordered = np.sort(samples, axis=1)
    return ordered[:, k:n - k].mean(axis=1)


def iqm(values: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% of the values.

    ``floor(n / 4)`` values are cut from each end (as ``scipy.stats.trim_mean(x, 0.25)`` and
    rliable), so for fewer than 4 runs the IQM equals the mean.

    Example:
        >>> iqm(np.array([1.0, 2.0, 3.0, 100.0]))
        2.5
    """
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        raise ValueError("iqm of no values")
    return float(_iqm_rows(x[None, :])[0])


def _mean_rows(samples: np.ndarray) -> np.ndarray:
    return samples.mean(axis=1)


def bootstrap_ci(values: np.ndarray, statistic: str = "iqm", confidence: float = 0.95,
                 reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile-bootstrap confidence interval of ``statistic`` over runs.

    Resamples the ``n`` runs with replacement ``reps`` times (numpy Generator seeded with
    ``seed``), computes the statistic of each resample and returns its
    ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` percentiles.

    Args:
        values: one value per run, ``[n]``.
        statistic: ``"iqm"`` or ``"mean"``.
        confidence: the interval's coverage, in (0, 1).
        reps: bootstrap resamples.
        seed: the resampling seed.

    Returns:
        ``(low, high)``; a single run gives the degenerate interval ``(x, x)``.
    """
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        raise ValueError("bootstrap of no values")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    fn: Callable[[np.ndarray], np.ndarray] = {"iqm": _iqm_rows, "mean": _mean_rows}[statistic]
    rng = np.random.default_rng(seed)
    stats = fn(x[rng.integers(0, x.size, size=(reps, x.size))])  # [reps]
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(stats, [tail, 100.0 - tail])
    return float(low), float(high)


@dataclass(frozen=True)
class Aggregate:
    """Summary of one table cell over runs (seeds).

    Attributes:
        n: number of runs.
        mean: mean over runs.
        std: sample std over runs (ddof = 1; NaN for a single run).
        iqm: interquartile mean.
        ci_low: bootstrap 95% CI of the IQM, low end.
        ci_high: high end.
    """

    n: int
    mean: float
    std: float
    iqm: float
    ci_low: float
    ci_high: float


def aggregate(values: np.ndarray, confidence: float = 0.95) -> Aggregate:
    """Mean, std, IQM and the IQM's bootstrap CI of per-run values ``[n]`` (n >= 1)."""
    x = np.asarray(values, dtype=float)
    low, high = bootstrap_ci(x, "iqm", confidence)
    std = float(x.std(ddof=1)) if x.size > 1 else float("nan")
    return Aggregate(int(x.size), float(x.mean()), std, iqm(x), low, high)


def subsample_indices(n: int, max_points: int) -> np.ndarray:
    """At most ``max_points`` evenly spaced indices into ``n`` points, first and last included."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))
