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

from ..judging import verdict as V
from ..judging.verdict import Resampler, Verdict
from ..numerics import circuits
from ..numerics.envs import env_spec, make_env
from ..records.metrics import agent_series, gradient_stats, loss_curve, rolling_mean, steps_before_first_stop


@dataclass(frozen=True)
class Expectation:
    """What the paper reports an environment's gradient curves do during training (claim 4)."""

    trend: Literal["rise_peak_fall", "keep_rising"]
    quote: str  # the paper's sentence (Sec. 4.4, Fig. 4)
    peak_step: int | None = None  # training step the paper puts the peak at, if it says


EXPECTATIONS: dict[str, Expectation] = {
    "CartPole-v0": Expectation("rise_peak_fall", "one can see that they increase in the training's early stages, "
                               "peak and then decrease on Cartpole-v0", peak_step=10_000),
    "Acrobot-v1": Expectation("keep_rising", "the gradients of the models trained on Acrobot-v1 consistently "
                              "increase throughout training"),
}
PEAK_QUOTE = "start to decrease around the 10000 training-step mark"  # Sec. 4.4, Fig. 4
TREND_WHERE = "Sec. 4.4, Fig. 4"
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

_RANDOM: dict = {}  # (env, episodes, seed) -> (mean, SE): a pure function of its key, so never stale


def random_policy_stats(env_id: str, n_episodes: int = 50, seed: int = 0) -> tuple[float, float]:
    """Mean return of a uniformly random policy on the real environment and its standard error, over
    ``n_episodes`` episodes from the package's own seed (cached: the rollouts take a second)."""
    key = (env_id, n_episodes, seed)
    if key not in _RANDOM:
        env, rng, returns = make_env(env_id), np.random.default_rng(seed), []
        env.reset(seed=seed)
        for _ in range(n_episodes):
            done, total = False, 0.0
            while not done:
                _, reward, term, trunc, _ = env.step(int(rng.integers(env_spec(env_id).actions)))
                total += reward
                done = term or trunc
            returns.append(total)
            env.reset()
        _RANDOM[key] = (float(np.mean(returns)), float(np.std(returns, ddof=1) / np.sqrt(n_episodes)))
    return _RANDOM[key]


def random_policy_return(env_id: str, n_episodes: int = 50, seed: int = 0) -> float:
    """Mean return of a uniformly random policy (:func:`random_policy_stats`)."""
    return random_policy_stats(env_id, n_episodes, seed)[0]


def random_stats(env_id: str, random_returns: dict | None) -> tuple[float, float]:
    """(mean, SE) of random play: measured, or given by ``random_returns`` (then known exactly: SE 0)."""
    base = (random_returns or {}).get(env_id)
    return random_policy_stats(env_id) if base is None else (float(base), 0.0)


def random_return(env_id: str, random_returns: dict | None) -> float:
    return random_stats(env_id, random_returns)[0]


def goal(env_id: str, share: float, random_returns: dict | None) -> float:
    """The return that closes ``share`` of the gap between random play and the solve threshold."""
    base = random_return(env_id, random_returns)
    return base + share * (env_spec(env_id).solve_threshold - base)


def margin(env_id: str, random_returns: dict | None) -> float:
    """The equivalence margin on returns: EQUIV_SHARE of the gap from random play to solved."""
    return goal(env_id, V.th().EQUIV_SHARE, random_returns) - random_return(env_id, random_returns)


def at_random(r, rs: Resampler, random_returns: dict | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """"No better than random guessing" per resample (claim 1's rule): +1 where the final return lies below
    random play + margin beyond the noise of both, -1 where above it beyond the noise, 0 otherwise; with the
    final return and its SE."""
    final, se = agent_mean_and_se(r, rs, per_agent_final(r))
    base, base_se = random_stats(env_of(r), random_returns)
    return V.not_below(base - final, np.hypot(se, base_se), margin(env_of(r), random_returns)), final, se


def beats_random(r, random_returns: dict | None = None) -> bool:
    """The observed run is shown better than random play: its final return lies above random play + the margin
    beyond the noise (:func:`at_random`, claim 1's rule)."""
    return bool(at_random(r, Resampler("observed", resamples=0), random_returns)[0][0] < 0)


# --------------------------------------------------------------------------- per-agent statistics, resampled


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


def per_agent_final(r, last: int = 100) -> np.ndarray:
    """Each agent's mean return over its last ``last`` episodes: (A,)."""
    return np.nanmean(np.asarray(r.metrics["returns"], dtype=float)[:, -last:], axis=1)


def per_agent_mean(r) -> np.ndarray:
    """Each agent's mean return over all its episodes (area under its curve): (A,)."""
    return np.nanmean(np.asarray(r.metrics["returns"], dtype=float), axis=1)


def learned(r, rs: Resampler, random_returns: dict | None = None) -> np.ndarray:
    """The one "learned" line (verdict.LEARNED_GAP) under the noise rule, per resample: +1 the final return
    lies above the line beyond the agents' noise, -1 below it, 0 within the noise."""
    final, se = agent_mean_and_se(r, rs, per_agent_final(r))
    return V.beyond(final, se, goal(env_of(r), V.th().LEARNED_GAP, random_returns))


# --------------------------------------------------------------------------- gradient and loss curves


def _curve_summary(c: np.ndarray, steps: np.ndarray, windows: dict | None = None) -> dict[str, np.ndarray]:
    """start, peak, peak_step, end and median of every row of curves c (B, T) whose columns are at ``steps``;
    ``interior``: the maximum lies outside the first and last EDGE_SHARE of the curve (a peak, not a curve still
    rising when cut or falling from its start); ``late_slope``: the least-squares slope over the second half;
    and the mean over each window name -> (first step, end step) as "mean@name" (NaN where the curve
    does not reach the window's end)."""
    head, at = max(1, c.shape[1] // V.START_SHARE), c.argmax(1)
    out = {"start": c[:, :head].mean(1), "peak": c.max(1), "peak_step": steps[at],
           "interior": _interior(at, c.shape[1]), "end": c[:, -1], "median": np.median(c, axis=1),
           "late_slope": _late_slope(c, steps)}
    for name, (a, b) in (windows or {}).items():
        cols = (steps >= a) & (steps < b)
        step = steps[1] - steps[0] if len(steps) > 1 else 1  # 1 per step, or one block of steps
        reach = cols.any() and steps[-1] + step >= b
        out[f"mean@{name}"] = c[:, cols].mean(1) if reach else np.full(len(c), np.nan)
    return out


def _interior(at: np.ndarray, length: int) -> np.ndarray:
    """Whether a curve's maximum at index ``at`` is a peak: outside its first and last EDGE_SHARE."""
    edge = max(1, round(V.EDGE_SHARE * length))
    return (at >= edge) & (at < length - edge)


def _late_slope(c: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Least-squares slope per step of every row of c (B, T) over its second half: (B,)."""
    xs = np.asarray(steps[c.shape[1] // 2:], dtype=float)
    if len(xs) < 2:
        return np.full(len(c), np.nan)
    xc = xs - xs.mean()
    tail = c[:, c.shape[1] // 2:]
    return (tail - tail.mean(1, keepdims=True)) @ xc / (xc @ xc)


def _resampled_blocks(r, key: str, rs: Resampler, steps: int, window: int):
    """Per-agent block means of a per-step series over the first ``steps`` steps, the resample weights
    (rows 1..), the rolling window in blocks and the last step of each block."""
    x, stride = agent_series(r.metrics, key)
    blocks = max(steps // stride, 1)
    x = x[:, :blocks]
    ends = np.minimum((np.arange(blocks) + 1) * stride - 1, steps - 1)
    return x, rs.weights(r, len(x))[1:], max(1, round(window / stride)), ends


def gradient_summary(r, rs: Resampler, window: int = 100, windows: dict | None = None) -> dict[str, np.ndarray] | None:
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
    parts = {"norm": [_curve_summary(mean0[None], every, windows)], "var": [_curve_summary(var0[None], every, windows)]}
    for i in range(0, len(w), CHUNK):
        mu, sq = w[i:i + CHUNK] @ x, w[i:i + CHUNK] @ x**2
        parts["norm"].append(_curve_summary(rolling_mean(mu, win) + off_mean, ends, windows))
        var = np.maximum(rolling_mean(np.maximum(sq - mu**2, 0), win) + off_var, 0)
        parts["var"].append(_curve_summary(var, ends, windows))
    out = {"steps": np.full(len(w) + 1, steps)}
    for name, chunks in parts.items():
        for key in chunks[0]:
            out[f"{name}.{key}"] = np.concatenate([c[key] for c in chunks])
    return out


def loss_peaks(r, rs: Resampler, window: int = 100) -> tuple[np.ndarray, bool]:
    """Highest rolling mean over agents of the loss per resample (row 0 from metrics.loss_curve), read on the
    gradients' window (the steps before the first stop, metrics.gradient_stats), and whether the observed
    maximum is an interior peak (not in the window's first or last EDGE_SHARE): (B,), bool."""
    return V.memoized(("loss_peaks", id(r), rs.key, window), lambda: _loss_peaks(r, rs, window))


def _loss_peaks(r, rs: Resampler, window: int) -> tuple[np.ndarray, bool]:
    observed = loss_curve(r.metrics, window)[:steps_before_first_stop(r.metrics)]
    if not len(observed):
        return np.full(rs.resamples + 1, np.nan), False
    x, w, win, ends = _resampled_blocks(r, "loss", rs, len(observed), window)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():  # agents that stopped are NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        offset = observed[ends] - rolling_mean(np.nanmean(x, axis=0), win)
        peaks = [np.array([np.nanmax(observed)])]
        for i in range(0, len(w), CHUNK):
            peaks.append(np.nanmax(rolling_mean(V.wmean(w[i:i + CHUNK], x), win) + offset, axis=1))
    interior = bool(_interior(np.argmax(observed), len(observed)))
    return np.concatenate(peaks), interior


# --------------------------------------------------------------------------- comparisons


def pairs(results, axis: str, key: Callable) -> list[tuple]:
    """Pairs (axis on, axis off) of runs equal in everything key(r) returns, in first-seen order."""
    on, off = {}, {}
    for r in results:
        (on if getattr(model(r), axis) else off)[key(r)] = r
    return [(on[k], off[k]) for k in on if k in off]


def left_out(part: V.Part, env: str, names: Sequence[str], reason: str) -> list[Verdict]:
    """One "not enough data" row for the runs or pairs a check could not judge, or none."""
    if not names:
        return []
    listed = ": " + "; ".join(names) if len(names) <= 2 else " (listed in the details)"
    return [part.unknown(env, f"{len(names)} left out, {reason}{listed}", left_out=list(names))]


AHEAD, NOT_AHEAD = "ahead", "not ahead"  # what a pair's first run is expected to be, by the paper's words


def compare_pairs(part: V.Part, env: str, compared: list[tuple], expect: list[str], every: bool,
                  random_returns: dict | None) -> list[Verdict]:
    """Each pair (a, b): the difference of mean return over all episodes under the noise rule, against
    what the paper expects of it (a AHEAD of b, or NOT_AHEAD: the paper's stated exception). A pair
    agrees when a is ahead beyond the noise (AHEAD), or, for the exception, an absence, when a's lead lies
    below the equivalence margin beyond the noise (non-inferiority of b, verdict.not_below); it contradicts
    when a trails beyond the noise (AHEAD) or leads by more than the margin beyond it (NOT_AHEAD); otherwise
    it is level. ``every``: holds when every pair agrees,
    against when one contradicts; else ("most") holds when more than MAJORITY of them agree, against
    when at least 1 - MAJORITY contradict. A pair neither of whose runs is shown better than random play
    (claim 1's rule, :func:`at_random`) compares two failures to learn: its own "not enough data" row."""
    if not compared or not enough_returns([r for p in compared for r in p]):
        return [part.unknown(env, f"no comparable pairs with {V.MIN_EPISODES}+ episodes")]
    keep = [beats_random(a, random_returns) or beats_random(b, random_returns) for a, b in compared]
    informative = [(p, e) for p, e, k in zip(compared, expect, keep) if k]
    dropped = [f"{config_label(a)} vs {config_label(b)}" for (a, b), k in zip(compared, keep) if not k]
    rows = left_out(part, env, dropped, "neither run is shown better than random play (claim 1's rule)")
    if not informative:
        return rows
    rs = Resampler(f"{part.claim}:{part.short}:{env}")
    stats = [(agent_mean_and_se(a, rs, per_agent_mean(a)), agent_mean_and_se(b, rs, per_agent_mean(b)))
             for (a, b), _ in informative]
    diffs = np.stack([ma - mb for (ma, _), (mb, _) in stats])  # (P, B)
    ses = np.stack([np.hypot(sa, sb) for (_, sa), (_, sb) in stats])
    side = V.beyond(diffs, ses)
    exp_ahead = np.array([e == AHEAD for _, e in informative])[:, None]
    # the stated exception is an absence ("this is not the case"): by non-superiority within the margin
    not_ahead = V.not_below(-diffs, ses, margin(env, random_returns))
    agree = np.where(exp_ahead, side > 0, not_ahead > 0)
    contra = np.where(exp_ahead, side < 0, not_ahead < 0)
    if every:
        holds, fails = agree.all(0), contra.any(0)
    else:
        holds, fails = agree.mean(0) > V.th().MAJORITY, contra.mean(0) >= 1 - V.th().MAJORITY
    d0, s0 = diffs[:, 0], ses[:, 0]
    labels = [f"{config_label(a)} vs {config_label(b)}" for (a, b), _ in informative]
    powers = [V.power(d, se, len(per_agent_mean(a))) for d, se, ((a, _), _) in zip(d0, s0, informative)]
    cells = []
    for (_, e), d, z, g, c in zip(informative, d0, d0 / s0, agree[:, 0], contra[:, 0]):
        state = "agrees" if g else "contradicts" if c else "level"
        cells.append(f"{d:+.1f} (z {z:+.2f}, {'exception: ' if e == NOT_AHEAD else ''}{state})")
    headline = f"{int(agree[:, 0].sum())}/{len(d0)} pairs agree; mean-return difference " + ", ".join(cells)
    details = {"pairs": [[config_label(a), config_label(b)] for (a, b), _ in informative],
               "expect": [e for _, e in informative],
               "difference": d0, "stderr": s0, "agrees": agree[:, 0], "contradicts": contra[:, 0],
               "first": [float(ma[0]) for (ma, _), _ in stats], "second": [float(mb[0]) for _, (mb, _) in stats],
               "power": dict(zip(labels, powers))}
    undecided = [p for p, g, c in zip(powers, agree[:, 0], contra[:, 0]) if not (g or c)]
    row_power = V.weakest(undecided or [p for p, (_, e) in zip(powers, informative) if e == AHEAD] or powers)
    return [part.decide(env, V.codes(holds, fails), headline, details, power=row_power)] + rows


# --------------------------------------------------------------------------- claim 4: gradient trend

TREND_TEXT = {
    "rise_peak_fall": "Gradient norm and variance rise early in training, peak, then fall",
    "keep_rising": "Gradient norm and variance keep rising during training",
}


def gradient_summaries(results, key: str, windows: dict | None = None) -> dict[int, dict | None]:
    """gradient_summary of every run (id -> summary or None), all resampled by one Resampler(key);
    ``windows`` maps an environment to its named step windows (see _curve_summary)."""
    def compute():
        rs = Resampler(key)
        return {id(r): gradient_summary(r, rs, windows=(windows or {}).get(env_of(r))) for r in results}

    return V.memoized(("gradient_summaries", key, tuple(map(id, results)), repr(windows)), compute)


def _follows(s: dict, curve: str, trend: str) -> np.ndarray:
    """Per resample, whether one curve follows ``trend``: "rise_peak_fall" an interior peak (EDGE_SHARE) that
    start and end lie below PEAK_DROP of; "keep_rising" ("consistently increase") a slope over the second half
    above zero beyond the noise (the spread of its resamples) and an end above the start."""
    start, peak, end = s[f"{curve}.start"], s[f"{curve}.peak"], s[f"{curve}.end"]
    if trend == "rise_peak_fall":
        return (start < V.th().PEAK_DROP * peak) & (end < V.th().PEAK_DROP * peak) & s[f"{curve}.interior"]
    slope = s[f"{curve}.late_slope"]
    return (V.beyond(slope, V.boot_se(slope)) > 0) & (end > start)


EXTENSION_NOTE = ("this package's extension: claim 4's Fig. 4 shapes applied to other runs; of these the paper "
                  "says only")


def trend_part(claim: str, exp: Expectation, extension: str | None = None) -> V.Part:
    """Claim 4's part for one expectation; ``extension`` (the paper's own words on those runs) marks
    it as this package's test on runs the sentence was not written about."""
    if extension is None:
        return V.Part(claim, TREND_TEXT[exp.trend], exp.quote, TREND_WHERE, ("PEAK_DROP", "MAJORITY"))
    return V.Part(claim, TREND_TEXT[exp.trend] + " (extension)", f"{EXTENSION_NOTE}: {extension}", TREND_WHERE,
                  ("PEAK_DROP", "MAJORITY"), extension=True)


def gradient_trend(claim: str, results, summaries: dict, extension: str | None = None) -> list[Verdict]:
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
        part = trend_part(claim, exp, extension)
        judged = [r for r in runs if summaries[id(r)] is not None]
        short = [config_label(r) for r in runs if summaries[id(r)] is None]
        if judged:
            votes = np.stack([_follows(summaries[id(r)], c, exp.trend) for r in judged for c in ("norm", "var")])
            share = votes.mean(0)
            ok = share > V.th().MAJORITY
            details = {"curves": [f"{config_label(r)} {c}" for r in judged for c in ("norm", "var")],
                       "follows": votes[:, 0], **_summary_details(judged, summaries)}
            out.append(part.decide(env, V.codes(ok, ~ok), f"{int(votes[:, 0].sum())}/{len(votes)} curves follow it",
                                   details))
        out += left_out(part, env, short, TOO_SHORT)
        if not judged and not short:
            out.append(part.unknown(env, "no runs"))
        if exp.peak_step:
            out.append(peak_location(claim, env, exp.peak_step, runs, summaries, extension))
    return out


def _summary_details(runs, summaries: dict) -> dict:
    keys = ("steps", "norm.start", "norm.peak", "norm.peak_step", "norm.end", "var.start", "var.peak",
            "var.peak_step", "var.end")
    return {k: [float(summaries[id(r)][k][0]) for r in runs] for k in keys}


def peak_location(claim: str, env: str, step: int, runs, summaries: dict, extension: str | None = None) -> Verdict:
    """The curves peak within a factor PEAK_WINDOW of ``step``, judged on runs whose series before the
    first stop reach PEAK_SPAN x step (the paper's settings; shorter runs cannot show a later fall)."""
    short = f"The gradient peak lies around {step:,} training steps"
    uses = ("PEAK_WINDOW", "MAJORITY")
    part = (V.Part(claim, short, PEAK_QUOTE, TREND_WHERE, uses) if extension is None else
            V.Part(claim, short + " (extension)", f"{EXTENSION_NOTE}: {extension}", TREND_WHERE, uses, True))
    need = int(V.PEAK_SPAN * step)
    long = [r for r in runs if summaries[id(r)] is not None and summaries[id(r)]["steps"][0] >= need]
    if not long:
        longest = max((int(summaries[id(r)]["steps"][0]) for r in runs if summaries[id(r)] is not None), default=0)
        here = f"longest here {longest:,}" if longest else f"every run here has fewer than {V.MIN_TRAIN_STEPS}"
        return part.unknown(env, f"needs {need:,}+ training steps before the first stop (paper settings); {here}",
                            needed_steps=need)
    lo, hi = step / V.th().PEAK_WINDOW, step * V.th().PEAK_WINDOW
    at = np.stack([summaries[id(r)][f"{c}.peak_step"] for r in long for c in ("norm", "var")])
    peak = np.stack([summaries[id(r)][f"{c}.interior"] for r in long for c in ("norm", "var")])  # a maximum at an
    hits = (at >= lo) & (at <= hi) & peak  # edge is no peak: it counts as not around the step
    ok = hits.mean(0) > V.th().MAJORITY
    headline = f"{int(hits[:, 0].sum())}/{len(at)} curves peak in {lo:,.0f}..{hi:,.0f}: " + ", ".join(
        f"{int(s):,}" + ("" if p else " (edge: no peak)") for s, p in zip(at[:, 0], peak[:, 0]))
    return part.decide(env, V.codes(ok, ~ok), headline,
                       {"runs": [config_label(r) for r in long], "peak_steps": at[:, 0], "interior": peak[:, 0],
                        "window": [lo, hi]})
