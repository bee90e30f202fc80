"""Aggregates of the paper's section 4.1 (SPEC S5) over the agents of one run.

Returns: mean and standard deviation over agents per episode. Gradients: at
each training step t, the mean over agents of the gradient norm and the
variance over agents of that norm, restricted to steps before the first agent
solved, then smoothed by a trailing rolling mean over 100 training steps.
"""
from __future__ import annotations

import warnings

import numpy as np


def return_stats(returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation over agents of the return of each episode: (M,), (M,)."""
    return np.nanmean(returns, axis=0), np.nanstd(returns, axis=0)


def steps_before_first_stop(series: np.ndarray) -> int:
    """Training steps before the first agent solved (or otherwise stopped training).

    A solved agent stops training at once (SPEC S4), so its own series ends at its solve; an agent
    that played all its episodes stops too. The shortest series is therefore the cut, and every
    step before it has a value from every agent.
    """
    counts = np.sum(~np.isnan(series), axis=1)
    return int(counts.min()) if len(counts) else 0


def rolling_mean(x: np.ndarray, window: int = 100) -> np.ndarray:
    """Trailing mean over the last ``window`` values (fewer at the start); NaNs are skipped."""
    x = np.asarray(x, dtype=float)
    valid = ~np.isnan(x)
    csum = np.concatenate([[0.0], np.cumsum(np.where(valid, x, 0.0))])
    ccount = np.concatenate([[0], np.cumsum(valid)])
    hi = np.arange(1, len(x) + 1)
    lo = np.maximum(0, hi - window)
    count = ccount[hi] - ccount[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, (csum[hi] - csum[lo]) / np.maximum(count, 1), np.nan)


def gradient_stats(norms: np.ndarray, window: int = 100, before_solve: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Rolling mean over agents of the gradient norm and rolling variance over agents, per step.

    norms is (agents, steps), NaN-padded; the result is cut at the first solve when before_solve.
    """
    T = steps_before_first_stop(norms) if before_solve else norms.shape[1]
    cut = norms[:, :T]
    if cut.shape[1] == 0:
        return np.array([]), np.array([])
    with warnings.catch_warnings():  # all-NaN columns are expected after agents finish
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(cut, axis=0)
        var = np.nanvar(cut, axis=0)
    return rolling_mean(mean, window), rolling_mean(var, window)


def solved_fraction(solved_episode: np.ndarray) -> float:
    """Fraction of agents that met the solve rule."""
    return float(np.mean(np.asarray(solved_episode) >= 0))


def final_return(returns: np.ndarray, last: int = 100) -> float:
    """Mean over agents of the mean return over their last ``last`` episodes."""
    return float(np.nanmean(returns[:, -last:]))
