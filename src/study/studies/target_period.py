"""Target-network period C (paper Fig. 5, 6): claim 6 of docs/study.md#s9, one row per part and environment."""
from __future__ import annotations

import numpy as np

from .. import plots
from .. import verdict as V
from ..verdict import Resampler, Verdict
from . import _rl
from ._panels import draw
from ._rl import env_of, envs

NAME = "target_period"
PARAMS = "params/target_period.yaml"
PANELS = {  # the paper's panels: Fig. 5 returns above the loss, Fig. 6 norm above variance, per environment
    "fig5_target_returns_loss": lambda results: plots.plot_runs(results, ("returns", "loss"), window=10,
                                                                metrics_down=True, envs_across=True),
    "fig6_target_gradients": lambda results: plots.plot_gradients(results, metrics_down=True, envs_across=True),
}
PARTS = {
    "speed": "Larger C -> slower convergence",
    "small": "C = 1 as good as or better than moderate C",
    "loss": "Loss more stable (lower peaks) as C grows",
}
MIN_PERIODS = 3  # a monotone trend in C needs at least three values of C


def panels(results, out, names=None):
    """Save Fig. 5 (returns and loss) and Fig. 6 (gradients), or only ``names``; returns the files written."""
    return draw(PANELS, results, out, names)


def claims(results, random_returns: dict | None = None) -> list[Verdict]:
    """Claim 6, three parts per environment. The return parts read only environments where some C learned
    beyond random play; an environment left out is its own "not enough data" row."""
    out = []
    for test in PARTS:
        for env in envs(results):
            runs = sorted((r for r in results if env_of(r) == env), key=lambda r: r.config.dqn.target_every)
            out.append(_judge(test, env, runs, random_returns))
    return out


def _judge(test: str, env: str, runs, random_returns: dict | None) -> Verdict:
    part = PARTS[test]
    if len(runs) < MIN_PERIODS or not _rl.enough_returns(runs):
        return V.unknown("6", part, env, f"needs {MIN_PERIODS}+ values of C with {V.MIN_EPISODES}+ episodes")
    if test != "loss" and not any(_rl.learned_observed(r, random_returns) for r in runs):
        return V.unknown("6", part, env, "no C learned beyond random play (too short to compare speeds)")
    rs = Resampler(f"6:{test}:{env}")
    cs = [r.config.dqn.target_every for r in runs]
    if test == "speed":
        auc = np.stack([_rl.mean_returns(r, rs) for r in runs], axis=-1)  # (B, C)
        return _trend(part, env, cs, auc, "mean return")
    if test == "loss":
        peaks = np.stack([_rl.loss_peaks(r, rs) for r in runs], axis=-1)
        return _trend(part, env, cs, peaks, "loss peak")
    first, se = _rl.agent_mean_and_se(runs[0], rs, np.nanmean(runs[0].metrics["returns"], axis=1))
    second = _rl.mean_returns(runs[1], rs)
    ok = first + se >= second  # noise allowance: one standard error of the C = cs[0] mean over agents
    headline = f"C={cs[0]}: {first[0]:.1f} +- {se[0]:.1f} vs C={cs[1]}: {second[0]:.1f}"
    return V.decide("6", part, env, V.codes(ok, ~ok), headline,
                    {"C": cs[:2], "mean_return": [first[0], second[0]], "stderr": se[0]})


def _trend(part: str, env: str, cs: list[int], values: np.ndarray, what: str) -> Verdict:
    """Holds when Spearman(C, values) < 0; a constant series (rho NaN) is not enough data."""
    rho = np.asarray(V.spearman(cs, values))
    ok, bad = rho < 0, rho >= 0  # NaN is neither
    headline = f"Spearman(C, {what}) = {rho[0]:+.2f}; " + ", ".join(f"C={c}: {v:.3g}" for c, v in zip(cs, values[0]))
    details = {"C": cs, what.replace(" ", "_"): values[0], "rho": rho[0]}
    return V.decide("6", part, env, V.codes(ok, bad), headline, details)
