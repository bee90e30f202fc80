"""Target-network period C (paper Fig. 5, 6): claim 6 of docs/study.md#s9, one row per part and environment."""
from __future__ import annotations

import dataclasses

import numpy as np

from ..figures import plots
from ..judging import verdict as V
from ..judging.verdict import Resampler, Verdict
from ..records.metrics import loss_curve, steps_before_first_stop
from . import _rl
from ._panels import Caption, draw
from ._rl import env_of, envs

NAME = "target_period"
PARAMS = "params/target_period.yaml"
PANELS = {  # the paper's panels: Fig. 5 returns above the loss, Fig. 6 norm above variance, per environment
    "fig5_target_returns_loss": lambda results: plots.plot_runs(results, ("returns", "loss"), window=10,
                                                                metrics_down=True, envs_across=True),
    "fig6_target_gradients": lambda results: plots.plot_gradients(results, metrics_down=True, envs_across=True),
}
WHERE = "Sec. 4.5, Fig. 5"
PARTS = {
    "speed": V.Part("6", "Larger C -> slower convergence", "As C increases to substantial values, the models' speed "
                    "of convergence and performance start to decrease, as expected", WHERE, ("NOISE_Z", "LEARNED_GAP")),
    "small": V.Part("6", "C = 1 as good as or better than moderate C", "really low values of C (even a value of "
                    "C=1, which corresponds to a model that does not use a target network), achieve a level of "
                    "performance equal to or even better than moderate values of C", WHERE,
                    ("NOISE_Z", "EQUIV_SHARE")),
    "loss": V.Part("6", "Loss more stable (lower peaks) as C grows", "as C increases, the loss function becomes more "
                   "stable and the maximum values it achieves start decreasing", WHERE, ("NOISE_Z",)),
    "gradients": V.Part("6", "Gradient norm and variance peaks fall with C, like the loss", "both the gradients' norm "
                        "and variance exhibit a similar behavior to the loss functions", "Sec. 4.5, Fig. 6",
                        ("NOISE_Z",)),
}
MIN_PERIODS = 3  # a monotone trend in C needs at least three values of C


def panels(results, out, names=None):
    """Save Fig. 5 (returns and loss) and Fig. 6 (gradients), or only ``names``; returns the files written."""
    return draw(PANELS, results, out, names)


def claims(results, random_returns: dict | None = None) -> list[Verdict]:
    """Claim 6, four parts per environment, each row with its threshold sensitivity. The return parts
    read only environments where some C learned; an environment left out is its own row."""
    return V.with_sensitivity(lambda: _claims(results, random_returns))


def _claims(results, random_returns: dict | None) -> list[Verdict]:
    out = []
    for test in PARTS:
        for env in envs(results):
            runs = sorted((r for r in results if env_of(r) == env), key=lambda r: r.config.dqn.target_every)
            out.append(_judge(test, env, runs, random_returns))
    return out


def _judge(test: str, env: str, runs, random_returns: dict | None) -> Verdict:
    part = PARTS[test]
    if len(runs) < MIN_PERIODS or not _rl.enough_returns(runs):
        return part.unknown(env, f"needs {MIN_PERIODS}+ values of C with {V.MIN_EPISODES}+ episodes")
    if test in ("speed", "small") and not any(_rl.beats_random(r, random_returns) for r in runs):
        return part.unknown(env, "no C is shown better than random play (too short to compare speeds)")
    rs = Resampler(f"6:{test}:{env}")
    cs = [r.config.dqn.target_every for r in runs]
    if test == "speed":
        auc = np.stack([_rl.mean_returns(r, rs) for r in runs], axis=-1)  # (B, C)
        return _trend(part, env, cs, auc, "mean return")
    if test == "loss":
        judged = [_rl.loss_peaks(r, rs) for r in runs]
        keep = [i for i, (_, interior) in enumerate(judged) if interior]
        if len(keep) < MIN_PERIODS:
            return _edge_unknown(part, env, cs, keep, "loss")
        peaks = np.stack([judged[i][0] for i in keep], axis=-1)
        return _stability(part, env, [cs[i] for i in keep], peaks, [runs[i] for i in keep], _edges(cs, keep))
    if test == "gradients":
        return _gradient_peaks(part, env, cs, runs)
    (first, se1), (second, se2) = (_rl.agent_mean_and_se(r, rs, _rl.per_agent_mean(r)) for r in runs[:2])
    se, m = np.hypot(se1, se2), _rl.margin(env, random_returns)
    side = V.not_below(first - second, se, m)  # "equal to or even better": non-inferiority within the margin
    headline = (f"C={cs[0]}: {first[0]:.1f} vs C={cs[1]}: {second[0]:.1f}, difference {first[0] - second[0]:+.1f} "
                f"+- {se[0]:.1f} (equivalence margin -{m:.1f})")
    return part.decide(env, V.codes(side > 0, side < 0), headline,
                       {"C": cs[:2], "mean_return": [first[0], second[0]], "stderr": se[0], "margin": m},
                       power=V.power(first[0] - second[0] + m, se[0], len(_rl.per_agent_mean(runs[0]))))


def _edges(cs: list[int], keep: list[int]) -> list[int]:
    """The C whose curve has no interior peak (its maximum in the first or last EDGE_SHARE of the window)."""
    return [c for i, c in enumerate(cs) if i not in keep]


def _edge_unknown(part: V.Part, env: str, cs: list[int], keep: list[int], what: str) -> Verdict:
    edges = ", ".join(f"C={c}" for c in _edges(cs, keep))
    return part.unknown(env, f"{len(keep)} of {len(cs)} {what} curves have an interior peak (needs {MIN_PERIODS}); "
                        f"no peak, the maximum at the window's edge (still rising when cut or falling from the "
                        f"start): {edges}", no_peak=_edges(cs, keep))


def _trend(part: V.Part, env: str, cs: list[int], values: np.ndarray, what: str, edges: list[int] = ()) -> Verdict:
    """Holds when Spearman(C, values) falls beyond the noise (verdict.rank_trend), against when it
    rises beyond it; a constant series or a rank within the noise is not enough data. ``edges``: the C left
    out for having no interior peak, named in the headline."""
    rho, side = V.rank_trend(cs, values)
    headline = f"Spearman(C, {what}) = {rho[0]:+.2f}; " + ", ".join(f"C={c}: {v:.3g}" for c, v in zip(cs, values[0]))
    headline += f"; no interior peak, left out: {', '.join(f'C={c}' for c in edges)}" if edges else ""
    details = {"C": cs, what.replace(" ", "_"): values[0], "rho": rho[0], "no_peak": list(edges)}
    return part.decide(env, V.codes(side < 0, side > 0), headline, details,
                       power=V.rank_power(rho[0], len(cs), "values of C"))


def _spread_after_peak(r) -> float:
    """How unstable the loss is once past its peak: the coefficient of variation (std / mean) of the per-step
    mean loss over agents from the peak of its rolling mean to the end of the gradients' window."""
    end = steps_before_first_stop(r.metrics)
    smooth, raw = loss_curve(r.metrics)[:end], loss_curve(r.metrics, window=1)[:end]
    tail = raw[int(np.nanargmax(smooth)):]
    return float(np.nanstd(tail) / np.nanmean(tail)) if len(tail) > 1 else float("nan")


def _stability(part: V.Part, env: str, cs: list[int], peaks: np.ndarray, runs, edges: list[int]) -> Verdict:
    """"The loss function becomes more stable and the maximum values it achieves start decreasing": both read.
    Holds when Spearman(C, loss peak) falls beyond the noise and Spearman(C, the loss's spread after its peak,
    :func:`_spread_after_peak`) does not rise beyond it; against: either rises beyond the noise."""
    row = _trend(part, env, cs, peaks, "loss peak", edges)
    spread = [_spread_after_peak(r) for r in runs]
    rho, side = V.rank_trend(cs, np.array(spread))
    headline = row.headline + f"; spread after the peak (std / mean) Spearman {rho:+.2f}: " + ", ".join(
        f"C={c}: {v:.2f}" for c, v in zip(cs, spread))
    details = {**row.details, "spread_after_peak": spread, "rho_spread": rho}
    if side > 0:  # the loss grows less stable with C beyond the noise: against, whatever the peaks say
        robustness = row.robustness if row.outcome == V.FAILS else None
        return dataclasses.replace(row, outcome=V.FAILS, robustness=robustness, headline=headline, details=details)
    return dataclasses.replace(row, headline=headline, details=details)


def _gradient_peaks(part: V.Part, env: str, cs: list[int], runs) -> Verdict:
    """Like the loss: the peaks of the gradient-norm and variance curves both fall with C beyond the noise."""
    summaries = _rl.gradient_summaries(runs, f"6:gradients:{env}")
    if any(summaries[id(r)] is None for r in runs):
        return part.unknown(env, _rl.TOO_SHORT)
    keep = [i for i, r in enumerate(runs) if all(summaries[id(r)][f"{c}.interior"][0] for c in ("norm", "var"))]
    if len(keep) < MIN_PERIODS:
        return _edge_unknown(part, env, cs, keep, "gradient")
    edges, runs, cs = _edges(cs, keep), [runs[i] for i in keep], [cs[i] for i in keep]
    out = {c: np.stack([summaries[id(r)][f"{c}.peak"] for r in runs], axis=-1) for c in ("norm", "var")}
    (rn, sn), (rv, sv) = (V.rank_trend(cs, out[c]) for c in ("norm", "var"))
    headline = (f"Spearman(C, peak): norm {rn[0]:+.2f}, variance {rv[0]:+.2f}; norm peaks "
                + ", ".join(f"C={c}: {v:.3g}" for c, v in zip(cs, out["norm"][0])))
    headline += f"; no interior peak, left out: {', '.join(f'C={c}' for c in edges)}" if edges else ""
    details = {"C": cs, "norm_peak": out["norm"][0], "var_peak": out["var"][0], "rho_norm": rn[0], "rho_var": rv[0],
               "no_peak": edges}
    power = V.weakest([V.rank_power(rn[0], len(cs), "values of C"), V.rank_power(rv[0], len(cs), "values of C")])
    return part.decide(env, V.codes((sn < 0) & (sv < 0), (sn > 0) | (sv > 0)), headline, details, power=power)


# --------------------------------------------------------------------------- the notebook's text

CIRCUITS_HEADING = "The circuit: Skolik data re-uploading with both scalings"
CAPTIONS = (  # the notebook's figure sections, shown by study.notebook.show: the paper's words by its panels
    Caption("Fig. 5: returns and loss", ("fig5_target_returns_loss",),
            shows="""
            The data re-uploading model with both scalings trainable, trained with increasing target-network update
            periods C (the target network copies the online one every C steps): per environment, the mean return per
            episode (top) and the TD loss per training step (bottom; mean over agents, rolling mean over 100
            training steps, log scale).
            """,
            look="""
            Larger C converges more slowly, while C = 1 (no target network) does as well as moderate C. The loss
            peaks fall as C grows: the paper reads the instability of moving targets (small C) as what drives the
            loss, and with it the gradients of Fig. 6, up. Colour runs from dark (small C) to light (large C); each
            environment has its own values of C and its own legend.
            """),
    Caption("Fig. 6: gradients", ("fig6_target_gradients",),
            shows="""
            For the same runs, the mean gradient norm over agents (top) and its variance over agents (bottom) per
            training step, before the first agent solved, rolling mean over 100 training steps.
            """,
            look="""
            Small C (targets that move at every step) gives the largest, most erratic gradient norms and variances,
            yet those agents learn about as fast as with larger C; increasing C makes the gradients more controlled,
            as it does the loss.
            """),
)
CLAIMS_HEADING = "Claim 6, checked on this run"
