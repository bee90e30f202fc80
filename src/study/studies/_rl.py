"""Shared helpers of the RL studies' claims: what each environment is expected to show, per-agent
statistics with their bootstrap resamples, and the comparisons several claims use.

Environment-specific expectations are data (:data:`EXPECTATIONS`): a new environment adds one entry;
an environment without one gets a "not enough data" row naming the missing entry.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Callable, Literal, Sequence

import numpy as np

from .. import circuits
from .. import verdict as V
from ..envs import env_spec, make_env
from ..metrics import agent_series, gradient_stats, loss_curve, rolling_mean
from ..verdict import Resampler, Verdict


@dataclass(frozen=True)
class Expectation:
    """What the paper reports an environment's gradient curves do during training (claim 4)."""

    trend: Literal["rise_peak_fall", "keep_rising"]
    peak_step: int | None = None  # training step the paper puts the peak at, if it says


EXPECTATIONS: dict[str, Expectation] = {
    "CartPole-v0": Expectation("rise_peak_fall", peak_step=10_000),  # paper section 4.3
    "Acrobot-v1": Expectation("keep_rising"),  # paper section 4.3: "consistently increase"
}
TOO_SHORT = f"fewer than {V.MIN_TRAIN_STEPS} training steps before the first stop"  # why a run is left out
CHUNK = 64  # resamples per vectorised block of per-step curves (bounds memory: CHUNK x steps floats)


def env_of(r) -> str:
    return r.config.env


def model(r):
    return r.config.model


def envs(results) -> list[str]:
    """Environments of results in first-seen order."""
    return list(dict.fromkeys(env_of(r) for r in results))


def config_label(r) -> str:
    """A run in words from its config alone (family, qubits, the switches of its family, C), for claims.json;
    plots.describe is the figure-legend label, which names only what varies within a figure."""
    m = model(r)
    bits = [m.family, f"n={m.n_qubits}"]
    short = {"input_scaling": "in", "output_scaling": "out", "entanglement": "ent"}
    bits += [f"{short[s]}={'on' if getattr(m, s) else 'off'}" for s in circuits.get(m.family).switches]
    if r.config.dqn.target_every != 1:
        bits.append(f"C={r.config.dqn.target_every}")
    return " ".join(bits)


def episodes(r) -> int:
    return int(np.shape(r.metrics["returns"])[1])


def enough_returns(runs) -> bool:
    return bool(runs) and all(episodes(r) >= V.MIN_EPISODES for r in runs)


# --------------------------------------------------------------------------- random play and "learned"

_RANDOM: dict = {}


def random_policy_return(env_id: str, n_episodes: int = 50, seed: int = 0) -> float:
    """Mean return of a uniformly random policy on the real environment (cached)."""
    key = (env_id, n_episodes, seed)
    if key not in _RANDOM:
        env, rng, total = make_env(env_id), np.random.default_rng(seed), 0.0
        env.reset(seed=seed)
        for _ in range(n_episodes):
            done = False
            while not done:
                _, reward, term, trunc, _ = env.step(int(rng.integers(env_spec(env_id).actions)))
                total += reward
                done = term or trunc
            env.reset()
        _RANDOM[key] = total / n_episodes
    return _RANDOM[key]


def random_return(env_id: str, random_returns: dict | None) -> float:
    base = (random_returns or {}).get(env_id)
    return random_policy_return(env_id) if base is None else float(base)


def goal(env_id: str, share: float, random_returns: dict | None) -> float:
    """The return that closes ``share`` of the gap between random play and the solve threshold."""
    base = random_return(env_id, random_returns)
    return base + share * (env_spec(env_id).solve_threshold - base)


# --------------------------------------------------------------------------- per-agent statistics, resampled


def final_returns(r, rs: Resampler, last: int = 100) -> np.ndarray:
    """Mean over (resampled) agents of each agent's mean return over its last ``last`` episodes: (B,)."""
    per_agent = np.nanmean(np.asarray(r.metrics["returns"], dtype=float)[:, -last:], axis=1)
    return V.wmean(rs.weights(r, len(per_agent)), per_agent)


def mean_returns(r, rs: Resampler) -> np.ndarray:
    """Mean over (resampled) agents of the mean return over all episodes (area under the curve): (B,)."""
    per_agent = np.nanmean(np.asarray(r.metrics["returns"], dtype=float), axis=1)
    return V.wmean(rs.weights(r, len(per_agent)), per_agent)


def agent_mean_and_se(r, rs: Resampler, per_agent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean over (resampled) agents and its standard error: (B,), (B,)."""
    w = rs.weights(r, len(per_agent))
    return V.wmean(w, per_agent), np.sqrt(V.wvar(w, per_agent, ddof=1) / len(per_agent))


def solved_fractions(r, rs: Resampler) -> np.ndarray:
    solved = (np.asarray(r.metrics["solved_episode"]) >= 0).astype(float)
    return V.wmean(rs.weights(r, len(solved)), solved)


def learned(r, rs: Resampler, random_returns: dict | None = None) -> np.ndarray:
    """The package's learning rule per resample: final return >= random play + LEARNED_GAP of the gap."""
    return final_returns(r, rs) >= goal(env_of(r), V.LEARNED_GAP, random_returns)


def learned_observed(r, random_returns: dict | None = None) -> bool:
    return bool(learned(r, Resampler("observed", resamples=0), random_returns)[0])


# --------------------------------------------------------------------------- gradient and loss curves


def _curve_summary(c: np.ndarray, steps: np.ndarray) -> dict[str, np.ndarray]:
    """start, peak, peak_step, end and median of every row of curves c (B, T) whose columns are at ``steps``."""
    head = max(1, c.shape[1] // V.START_SHARE)
    return {"start": c[:, :head].mean(1), "peak": c.max(1), "peak_step": steps[c.argmax(1)],
            "end": c[:, -1], "median": np.median(c, axis=1)}


def _resampled_blocks(r, key: str, rs: Resampler, steps: int, window: int):
    """Per-agent block means of a per-step series over the first ``steps`` steps, the resample weights
    (rows 1..), the rolling window in blocks and the last step of each block."""
    x, stride = agent_series(r.metrics, key)
    blocks = max(steps // stride, 1)
    x = x[:, :blocks]
    ends = np.minimum((np.arange(blocks) + 1) * stride - 1, steps - 1)
    return x, rs.weights(r, len(x))[1:], max(1, round(window / stride)), ends


def gradient_summary(r, rs: Resampler, window: int = 100) -> dict[str, np.ndarray] | None:
    """Per resample summaries of the rolling mean-norm ("norm.*") and variance ("var.*") curves before
    the first stop; None when shorter than MIN_TRAIN_STEPS.

    Row 0 is the observed curves of metrics.gradient_stats. Resamples reweight the per-agent block means
    of metrics.agent_series: the variance over agents of block means misses the within-block spread of
    each agent's steps, so that part is carried over from the observed curve (an additive offset that
    makes the uniform resample equal the observed curve at every block end)."""
    mean0, var0 = gradient_stats(r.metrics, window)
    steps = len(mean0)
    if steps < V.MIN_TRAIN_STEPS:
        return None
    x, w, win, ends = _resampled_blocks(r, "grad_norm_total", rs, steps, window)
    x = np.nan_to_num(x)  # before the first stop every agent has every step
    off_mean = mean0[ends] - rolling_mean(x.mean(0), win)
    off_var = var0[ends] - rolling_mean(x.var(0), win)
    every = np.arange(steps)
    parts = {"norm": [_curve_summary(mean0[None], every)], "var": [_curve_summary(var0[None], every)]}
    for i in range(0, len(w), CHUNK):
        mu, sq = w[i:i + CHUNK] @ x, w[i:i + CHUNK] @ x**2
        parts["norm"].append(_curve_summary(rolling_mean(mu, win) + off_mean, ends))
        parts["var"].append(_curve_summary(np.maximum(rolling_mean(np.maximum(sq - mu**2, 0), win) + off_var, 0), ends))
    out = {"steps": np.full(len(w) + 1, steps)}
    for name, chunks in parts.items():
        for key in chunks[0]:
            out[f"{name}.{key}"] = np.concatenate([c[key] for c in chunks])
    return out


def loss_peaks(r, rs: Resampler, window: int = 100) -> np.ndarray:
    """Highest rolling mean over agents of the loss, per resample (row 0 from metrics.loss_curve): (B,)."""
    observed = loss_curve(r.metrics, window)
    if not len(observed):
        return np.full(rs.resamples + 1, np.nan)
    x, w, win, ends = _resampled_blocks(r, "loss", rs, len(observed), window)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():  # agents that stopped are NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        offset = observed[ends] - rolling_mean(np.nanmean(x, axis=0), win)
        peaks = [np.array([np.nanmax(observed)])]
        for i in range(0, len(w), CHUNK):
            peaks.append(np.nanmax(rolling_mean(V.wmean(w[i:i + CHUNK], x), win) + offset, axis=1))
    return np.concatenate(peaks)


# --------------------------------------------------------------------------- comparisons


def pairs(results, axis: str, key: Callable) -> list[tuple]:
    """Pairs (axis on, axis off) of runs equal in everything key(r) returns, in first-seen order."""
    on, off = {}, {}
    for r in results:
        (on if getattr(model(r), axis) else off)[key(r)] = r
    return [(on[k], off[k]) for k in on if k in off]


def left_out(claim: str, part: str, env: str, names: Sequence[str], reason: str) -> list[Verdict]:
    """One "not enough data" row for the runs or pairs a check could not judge, or none."""
    if not names:
        return []
    listed = ": " + "; ".join(names) if len(names) <= 2 else " (listed in the details)"
    return [V.unknown(claim, part, env, f"{len(names)} left out, {reason}{listed}", left_out=list(names))]


def better_in(claim: str, part: str, env: str, compared: list[tuple], share: float,
              random_returns: dict | None) -> list[Verdict]:
    """Is the first run of each pair better (mean return over all episodes) in more than ``share`` of
    the pairs (share 1: in every pair)? Pairs where neither run learned are their own row."""
    if not compared or not enough_returns([r for p in compared for r in p]):
        return [V.unknown(claim, part, env, f"no comparable pairs with {V.MIN_EPISODES}+ episodes")]
    keep = [learned_observed(a, random_returns) or learned_observed(b, random_returns) for a, b in compared]
    informative = [p for p, k in zip(compared, keep) if k]
    dropped = [f"{config_label(a)} vs {config_label(b)}" for (a, b), k in zip(compared, keep) if not k]
    rows = left_out(claim, part, env, dropped, "neither run beat random play")
    if not informative:
        return rows
    rs = Resampler(f"{claim}:{part}:{env}")
    diffs = np.stack([mean_returns(a, rs) - mean_returns(b, rs) for a, b in informative])  # (P, B)
    wins = (diffs > 0).mean(0)
    ok = wins >= 1.0 if share >= 1 else wins > share
    d0 = diffs[:, 0]
    headline = (f"{int((d0 > 0).sum())}/{len(d0)} pairs higher; mean-return difference "
                + ", ".join(f"{d:+.1f}" for d in d0))
    details = {"pairs": [[config_label(a), config_label(b)] for a, b in informative], "difference": d0,
               "first": [float(mean_returns(a, rs)[0]) for a, _ in informative],
               "second": [float(mean_returns(b, rs)[0]) for _, b in informative]}
    return [V.decide(claim, part, env, V.codes(ok, ~ok), headline, details)] + rows


# --------------------------------------------------------------------------- claim 4: gradient trend

TREND_TEXT = {
    "rise_peak_fall": "Gradient norm and variance rise early in training, peak, then fall",
    "keep_rising": "Gradient norm and variance keep rising during training",
}


def gradient_summaries(results, key: str) -> dict[int, dict | None]:
    """gradient_summary of every run (id -> summary or None), all resampled by one Resampler(key)."""
    rs = Resampler(key)
    return {id(r): gradient_summary(r, rs) for r in results}


def _follows(s: dict, curve: str, trend: str) -> np.ndarray:
    start, peak, end = s[f"{curve}.start"], s[f"{curve}.peak"], s[f"{curve}.end"]
    if trend == "rise_peak_fall":
        inside = (s[f"{curve}.peak_step"] > 0) & (s[f"{curve}.peak_step"] < s["steps"] - 1)
        return (start < V.PEAK_DROP * peak) & (end < V.PEAK_DROP * peak) & inside
    return (end >= V.PEAK_DROP * peak) & (end > start)


def gradient_trend(claim: str, results, summaries: dict) -> list[Verdict]:
    """Claim 4 per environment: each curve (norm, variance) of each run votes for its environment's
    expected trend (EXPECTATIONS); more than half: holds. Too-short runs are their own row."""
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env]
        exp = EXPECTATIONS.get(env)
        if exp is None:
            out.append(V.unknown(claim, "Gradient trend during training", env,
                                 f"no expected trend declared for {env} (study.studies._rl.EXPECTATIONS)"))
            continue
        part = TREND_TEXT[exp.trend]
        judged = [r for r in runs if summaries[id(r)] is not None]
        short = [config_label(r) for r in runs if summaries[id(r)] is None]
        if judged:
            votes = np.stack([_follows(summaries[id(r)], c, exp.trend) for r in judged for c in ("norm", "var")])
            share = votes.mean(0)
            ok = share > V.MAJORITY
            details = {"curves": [f"{config_label(r)} {c}" for r in judged for c in ("norm", "var")],
                       "follows": votes[:, 0], **_summary_details(judged, summaries)}
            out.append(V.decide(claim, part, env, V.codes(ok, ~ok),
                                f"{int(votes[:, 0].sum())}/{len(votes)} curves follow it", details))
        out += left_out(claim, part, env, short, TOO_SHORT)
        if not judged and not short:
            out.append(V.unknown(claim, part, env, "no runs"))
        if exp.peak_step:
            out.append(peak_location(claim, env, exp.peak_step, runs, summaries))
    return out


def _summary_details(runs, summaries: dict) -> dict:
    keys = ("steps", "norm.start", "norm.peak", "norm.peak_step", "norm.end", "var.start", "var.peak",
            "var.peak_step", "var.end")
    return {k: [float(summaries[id(r)][k][0]) for r in runs] for k in keys}


def peak_location(claim: str, env: str, step: int, runs, summaries: dict) -> Verdict:
    """The curves peak within a factor PEAK_WINDOW of ``step``, judged on runs whose series before the
    first stop reach PEAK_SPAN x step (the paper's settings; shorter runs cannot show a later fall)."""
    part = f"The gradient peak lies around {step:,} training steps"
    need = int(V.PEAK_SPAN * step)
    long = [r for r in runs if summaries[id(r)] is not None and summaries[id(r)]["steps"][0] >= need]
    if not long:
        longest = max((int(summaries[id(r)]["steps"][0]) for r in runs if summaries[id(r)] is not None), default=0)
        here = f"longest here {longest:,}" if longest else f"every run here has fewer than {V.MIN_TRAIN_STEPS}"
        return V.unknown(claim, part, env, f"needs {need:,}+ training steps before the first stop "
                         f"(paper settings); {here}", needed_steps=need)
    lo, hi = step / V.PEAK_WINDOW, step * V.PEAK_WINDOW
    at = np.stack([summaries[id(r)][f"{c}.peak_step"] for r in long for c in ("norm", "var")])
    inside = ((at >= lo) & (at <= hi)).mean(0)
    ok = inside > V.MAJORITY
    headline = f"{int(((at[:, 0] >= lo) & (at[:, 0] <= hi)).sum())}/{len(at)} curves peak in {lo:,.0f}..{hi:,.0f}: " \
               + ", ".join(f"{int(s):,}" for s in at[:, 0])
    return V.decide(claim, part, env, V.codes(ok, ~ok), headline,
                    {"runs": [config_label(r) for r in long], "peak_steps": at[:, 0], "window": [lo, hi]})
