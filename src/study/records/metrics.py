"""Aggregates of the paper's section 4.1 (docs/study.md#s5) over the agents of one run.

Returns: mean and standard deviation over agents per episode. Gradients: at
each training step t, the mean over agents of the gradient norm and the
variance over agents of that norm, restricted to steps before the first agent
stopped training, then smoothed by a trailing rolling mean over 100 training steps.

Per-training-step statistics are evaluated every ``RESOLUTION`` (20) steps, from
block means over 20 steps: a rolling mean over 100 steps (any multiple of 20) is then
exact at every block end and linear in between, and the curves come back indexed by
training step. Other windows use single steps (full data only).
A run's full metrics and its digest (:mod:`study.records.digest`, per-step series stored as
those same block means, ``metrics["step_stride"]`` = 20) therefore give the same
curves and the same verdicts. Claims and plots read per-step series only through
the functions here, never through the raw keys.
"""
from __future__ import annotations

import warnings
from typing import Mapping, Sequence

import numpy as np

STEP_INDEX = "train_env_step"  # present in every run with per-training-step series
TRAIN_STEPS = "train_steps"  # (A,) training steps per agent, kept by digests
RESOLUTION = 20  # training steps per value of the per-step statistics; divides the panels' 100-step window


def return_stats(returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation over agents of the return of each episode: (M,), (M,)."""
    return np.nanmean(returns, axis=0), np.nanstd(returns, axis=0)


def step_stride(metrics: Mapping) -> int:
    """Training steps per stored value of the per-step series (1: full data)."""
    return int(metrics.get("step_stride", 1))


def per_step_keys(metrics: Mapping) -> list[str]:
    """Names of the per-training-step series, (agents, steps) each, in metrics order."""
    if STEP_INDEX not in metrics:
        return []
    shape = np.shape(metrics[STEP_INDEX])
    return [k for k, v in metrics.items() if "." not in k and np.ndim(v) == 2 and np.shape(v) == shape]


def training_steps(metrics: Mapping, key: str = "grad_norm_total") -> np.ndarray:
    """Training steps taken by each agent, (A,): its series are NaN after them."""
    if TRAIN_STEPS in metrics:
        return np.asarray(metrics[TRAIN_STEPS], dtype=np.int64)
    series = metrics[key] if key in metrics else metrics[STEP_INDEX]
    return np.sum(~np.isnan(np.asarray(series, dtype=float)), axis=1)


def steps_before_first_stop(x) -> int:
    """Training steps before the first agent solved (or otherwise stopped training).

    ``x`` is a run's metrics or one (agents, steps) NaN-padded series. A solved agent stops training at
    once (docs/study.md#s4), so its own series ends at its solve; an agent that played all its episodes
    stops too. The shortest series is therefore the cut, and every step before it has a value from
    every agent.
    """
    counts = training_steps(x) if isinstance(x, Mapping) else np.sum(~np.isnan(x), axis=1)
    return int(counts.min()) if len(counts) else 0


def rolling_mean(x: np.ndarray, window: int = 100, stride: int = 1) -> np.ndarray:
    """Trailing mean over the last ``window`` steps along the last axis (fewer at the start); NaNs are skipped.

    With ``stride`` > 1, x holds one value per block of ``stride`` steps and the window spans
    ``window / stride`` blocks.
    """
    x = np.asarray(x, dtype=float)
    window = max(1, round(window / stride))
    valid = ~np.isnan(x)
    zero = np.zeros(x.shape[:-1] + (1,))
    csum = np.concatenate([zero, np.cumsum(np.where(valid, x, 0.0), axis=-1)], axis=-1)
    ccount = np.concatenate([zero, np.cumsum(valid, axis=-1)], axis=-1)
    hi = np.arange(1, x.shape[-1] + 1)
    lo = np.maximum(0, hi - window)
    count = ccount[..., hi] - ccount[..., lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, (csum[..., hi] - csum[..., lo]) / np.maximum(count, 1), np.nan)


def block_mean(x: np.ndarray, stride: int) -> np.ndarray:
    """NaN-aware mean over consecutive blocks of ``stride`` values along the last axis (last block partial)."""
    x = np.asarray(x, dtype=float)
    if stride == 1:
        return x
    blocks = -(-x.shape[-1] // stride)
    pad = np.full(x.shape[:-1] + (blocks * stride - x.shape[-1],), np.nan)
    with warnings.catch_warnings():  # blocks after an agent stopped are all NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(np.concatenate([x, pad], axis=-1).reshape(x.shape[:-1] + (blocks, stride)), axis=-1)


def over_agents(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance over agents (axis 0) per step, NaN-aware: (T,), (T,)."""
    with warnings.catch_warnings():  # all-NaN columns are expected after agents finish
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(x, axis=0), np.nanvar(x, axis=0)


def agent_series(metrics: Mapping, key: str) -> tuple[np.ndarray, int]:
    """Per-agent block means of a per-step series, (A, blocks), and the steps per block (RESOLUTION)."""
    s = step_stride(metrics)
    return (block_mean(metrics[key], RESOLUTION), RESOLUTION) if s == 1 else (np.asarray(metrics[key], float), s)


def _blocks_over_agents(metrics: Mapping, key: str, stat: str, window: int) -> tuple[np.ndarray, int]:
    """Per block of steps, the block mean of the per-step mean or variance over agents; and the block size.

    Full data use RESOLUTION-step blocks when they divide ``window`` (a digest has no choice), else single steps."""
    s = step_stride(metrics)
    if s > 1:
        return np.asarray(metrics[f"{key}.agent_{stat}"], dtype=float), s
    s = RESOLUTION if window % RESOLUTION == 0 else 1
    mean, var = over_agents(np.asarray(metrics[key], dtype=float))
    return block_mean(mean if stat == "mean" else var, s), s


def _smoothed(metrics: Mapping, key: str, stat: str, steps: int, window: int, whole: bool) -> np.ndarray:
    """Rolling mean over ``window`` steps of an over-agents statistic, for training steps 0..steps-1.

    Exact at every block end, linear in between, held after the last block used; ``whole`` uses only
    blocks that end before ``steps`` (values from those steps alone), else the last partial one too."""
    values, s = _blocks_over_agents(metrics, key, stat, window)
    blocks = steps // s if whole else -(-steps // s)
    if blocks == 0:
        return np.full(steps, np.nan)
    smooth = rolling_mean(values[:blocks], window, s)
    at = np.minimum((np.arange(blocks) + 1) * s - 1, steps - 1)  # the last step of each block
    return np.interp(np.arange(steps), at, smooth)


def gradient_stats(x, window: int = 100, before_solve: bool = True,
                   key: str = "grad_norm_total") -> tuple[np.ndarray, np.ndarray]:
    """Rolling mean over agents of the gradient norm and rolling variance over agents, per step.

    ``x`` is a run's metrics (full or digest; ``key`` names the series) or one (agents, steps)
    NaN-padded array of norms. The curves are cut at the first solve when before_solve.
    """
    metrics = x if isinstance(x, Mapping) else {key: np.asarray(x, dtype=float)}
    steps = steps_before_first_stop(metrics) if before_solve else int(training_steps(metrics, key).max(initial=0))
    if steps == 0:
        return np.array([]), np.array([])
    return (_smoothed(metrics, key, "mean", steps, window, before_solve),
            _smoothed(metrics, key, "var", steps, window, before_solve))


def loss_curve(metrics: Mapping, window: int = 100) -> np.ndarray:
    """Rolling mean over ``window`` training steps of the mean loss over agents (paper Fig. 5)."""
    steps = int(training_steps(metrics, "loss").max(initial=0))
    return _smoothed(metrics, "loss", "mean", steps, window, whole=False)


def merge_metrics(results) -> dict:
    """One metrics dict from several runs whose keys are disjoint except for equal shared axes."""
    merged: dict = {}
    for r in results:
        for key, value in r.metrics.items():
            if key in merged and not np.array_equal(merged[key], value):
                raise ValueError(f"metric {key!r} differs between the runs being merged")
            merged[key] = value
    return merged


KEPT = ("step_stride", "digest_version")  # scalars that describe the layout, the same in every part


def pool_agents(parts: Sequence[Mapping]) -> dict:
    """One run's metrics from runs (or agent slices) of one config with other agents, in order: per-agent rows
    concatenated, per-step series NaN-padded to the longest, other scalars summed (compute time). In digests
    the per-block mean and variance over agents are recombined from each part's, weighted by the agents with
    data in the block: exact for the mean of whole blocks, the variance from block means (docs/study.md#s11)."""
    series = set(per_step_keys(parts[0]))
    out: dict = {}
    for name in parts[0]:
        values = [np.asarray(p[name]) for p in parts]
        if name in KEPT:
            out[name] = values[0]
        elif name.endswith((".agent_mean", ".agent_var")):
            continue
        elif values[0].ndim == 0:
            out[name] = np.array(sum(values))
        elif name in series:
            width = max(v.shape[1] for v in values)
            out[name] = np.concatenate([np.pad(v, ((0, 0), (0, width - v.shape[1])), constant_values=np.nan)
                                        for v in values])
        else:
            out[name] = np.concatenate(values)
    for name in parts[0]:
        if name.endswith(".agent_mean"):
            key = name.removesuffix(".agent_mean")
            out[name], var = _pooled_moments(parts, key)
            if f"{key}.agent_var" in parts[0]:
                out[f"{key}.agent_var"] = var
    return out


def _pooled_moments(parts: Sequence[Mapping], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Per block, the mean and variance over the agents of every part, from each part's (law of total variance)."""
    width = max(np.shape(p[f"{key}.agent_mean"])[0] for p in parts)
    agents, first, second = np.zeros(width), np.zeros(width), np.zeros(width)
    for p in parts:  # a digest without the variance of a series (docs/study.md#s5) pools its mean alone
        m = np.asarray(p[f"{key}.agent_mean"], dtype=float)
        v = np.asarray(p.get(f"{key}.agent_var", np.zeros_like(m)), dtype=float)
        n = np.sum(~np.isnan(np.asarray(p[key], dtype=float)), axis=0)[: len(m)]  # agents with data per block
        pad = (0, width - len(m))
        m, v, n = np.pad(m, pad), np.pad(v, pad), np.pad(n.astype(float), pad)
        has = n > 0
        agents += n
        first += np.where(has, n * m, 0.0)
        second += np.where(has, n * (v + m**2), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(agents > 0, first / agents, np.nan)
        var = np.where(agents > 0, np.maximum(second / agents - mean**2, 0.0), np.nan)
    return mean.astype(np.float32), var.astype(np.float32)
