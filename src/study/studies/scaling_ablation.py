"""Scaling ablation (paper Fig. 3, 4): Skolik baseline and re-uploading, input and output scaling
on/off; claims 1-5 of docs/study.md#s9, one row per part and environment."""
from __future__ import annotations

import numpy as np

from .. import plots
from .. import verdict as V
from ..verdict import Resampler, Verdict
from . import _rl
from ._panels import draw
from ._rl import config_label, env_of, envs, model

NAME = "scaling_ablation"
PARAMS = "params/scaling_ablation.yaml"
PANELS = {  # the paper's panels: Fig. 3 baseline (left) and re-uploading (right); Fig. 4 norm and variance
    "fig3_returns": lambda results: plots.plot_returns(
        results, window=10, split=lambda r: plots.family_name(model(r).family), skip=("family",)),
    "fig4_gradients": lambda results: plots.plot_gradients(
        [r for r in results if model(r).output_scaling],
        note="As in the paper, the models with trainable output scaling only: those without it do not learn "
             "(Fig. 3). Claims 4 and 5 read the same runs."),
}


def panels(results, out, names=None):
    """Save Fig. 3 (returns) and Fig. 4 (gradients), or only ``names``; returns the files written."""
    return draw(PANELS, results, out, names)


def claims(results, random_returns: dict | None = None) -> list[Verdict]:
    """Claims 1-5 on this study's runs (random_returns: env -> random-play return, to skip the rollouts)."""
    scaled = [r for r in results if model(r).output_scaling]
    summaries = _rl.gradient_summaries(scaled, f"{NAME}:gradients")
    return [
        *no_output_scaling(results, random_returns),
        *input_scaling(results, random_returns),
        *reuploading(results, random_returns),
        *_rl.gradient_trend("4", scaled, summaries),
        *reuploading_variance(scaled, summaries),
    ]


def no_output_scaling(results, random_returns: dict | None = None) -> list[Verdict]:
    """Claim 1: without trainable output scaling the final return is no better than random play
    (within NO_BETTER_GAP of the gap to the solve threshold), in every such run of an environment."""
    part = "No output scaling -> returns no better than a random policy"
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env and not model(r).output_scaling]
        if not _rl.enough_returns(runs):
            out.append(V.unknown("1", part, env, f"no runs without output scaling with {V.MIN_EPISODES}+ episodes"))
            continue
        rs = Resampler(f"1:{env}")
        limit = _rl.goal(env, V.NO_BETTER_GAP, random_returns)
        finals = np.stack([_rl.final_returns(r, rs) for r in runs])
        ok = (finals <= limit).all(0)
        headline = f"final {', '.join(f'{f:.1f}' for f in finals[:, 0])}; limit {limit:.1f}"
        details = {"runs": [config_label(r) for r in runs], "final": finals[:, 0], "limit": limit,
                   "random": _rl.random_return(env, random_returns)}
        out.append(V.decide("1", part, env, V.codes(ok, ~ok), headline, details))
    return out


def input_scaling(results, random_returns: dict | None = None) -> list[Verdict]:
    """Claim 2: trainable input scaling gives higher returns in every pair equal otherwise (output scaling on)."""
    part = "Input scaling -> higher returns than without, other settings equal"
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env and model(r).output_scaling]
        compared = _rl.pairs(runs, "input_scaling", lambda r: model(r).family)
        out += _rl.better_in("2", part, env, compared, 1.0, random_returns)
    return out


def reuploading(results, random_returns: dict | None = None) -> list[Verdict]:
    """Claim 3: re-uploading beats the baseline with the same scalings in most (more than half) settings."""
    part = "Data re-uploading -> higher returns in most settings"
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env]
        key = lambda r: (model(r).input_scaling, model(r).output_scaling)  # noqa: E731
        base = {key(r): r for r in runs if model(r).family == "skolik_baseline"}
        compared = [(r, base[key(r)]) for r in runs if model(r).family == "skolik_reuploading" and key(r) in base]
        out += _rl.better_in("3", part, env, compared, V.MAJORITY, random_returns)
    return out


def reuploading_variance(results, summaries: dict) -> list[Verdict]:
    """Claim 5: per environment, the run with the highest peak gradient variance is a re-uploading model."""
    part = "Re-uploading models have the largest gradient variance"
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env and summaries[id(r)] is not None]
        short = [config_label(r) for r in results if env_of(r) == env and summaries[id(r)] is None]
        if len({model(r).family for r in runs}) < 2:
            shorter = f" ({len(short)} runs shorter)" if short else ""
            out.append(V.unknown("5", part, env, f"needs both families with {V.MIN_TRAIN_STEPS}+ training steps"
                                 + shorter, left_out=short))
            continue
        peaks = np.stack([summaries[id(r)]["var.peak"] for r in runs])  # (R, B)
        top = peaks.argmax(0)
        ok = np.array([model(runs[i]).family == "skolik_reuploading" for i in top])
        headline = f"largest peak variance {peaks[top[0], 0]:.3g} from {config_label(runs[top[0]])}"
        details = {"runs": [config_label(r) for r in runs], "peak_variance": peaks[:, 0]}
        out.append(V.decide("5", part, env, V.codes(ok, ~ok), headline, details))
        out += _rl.left_out("5", part, env, short, _rl.TOO_SHORT)
    return out
