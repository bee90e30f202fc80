"""Scaling ablation (paper Fig. 3, 4): Skolik baseline and re-uploading, input and output scaling
on/off; claims 1-5 of docs/study.md#s9, one row per part and environment."""
from __future__ import annotations

import numpy as np

from ..figures import plots
from ..judging import verdict as V
from ..judging.verdict import Resampler, Verdict
from . import _rl
from ._panels import Caption, draw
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
    """Claims 1-5 on this study's runs (random_returns: env -> random-play return, to skip the rollouts),
    each row with its threshold sensitivity."""
    return V.with_sensitivity(lambda: _claims(results, random_returns))


def _claims(results, random_returns: dict | None) -> list[Verdict]:
    scaled = [r for r in results if model(r).output_scaling]
    summaries = _rl.gradient_summaries(scaled, f"{NAME}:gradients")
    return [
        *no_output_scaling(results, random_returns),
        *input_scaling(results, random_returns),
        *reuploading(results, random_returns),
        *_rl.gradient_trend("4", scaled, summaries),
        *reuploading_variance(scaled, summaries),
    ]


PERFORMANCE = "Sec. 4.3, Fig. 3"
NO_OUTPUT = V.Part("1", "No output scaling -> returns no better than a random policy",
                   "Agents that do not use trainable output scaling perform very poorly, no better than random "
                   "guessing", PERFORMANCE, ("EQUIV_SHARE", "NOISE_Z"))
INPUT = V.Part("2", "Input scaling -> higher returns than without, other settings equal",
               "models that use it consistently outperform models that do not", PERFORMANCE, ("NOISE_Z", "EQUIV_SHARE"))
REUPLOAD = V.Part("3", "Data re-uploading -> higher returns in most settings, except without input scaling on Acrobot",
                  "most models that use data re-uploading outperform those that do not in both environments [...] "
                  "However, this is not the case for the models without trainable input scaling in the Acrobot-v1 "
                  "environment", PERFORMANCE, ("NOISE_Z", "MAJORITY", "EQUIV_SHARE"))
EXCEPTION = ("Acrobot-v1", False)  # (environment, input scaling) where the paper says re-uploading does not lead
VARIANCE = V.Part("5", "Re-uploading models have the largest gradient variance",
                  "the data re-uploading models exhibit the highest gradient's variance among all models",
                  "Sec. 4.4, Fig. 4", ("NOISE_Z",))


def no_output_scaling(results, random_returns: dict | None = None) -> list[Verdict]:
    """Claim 1, "no better than random guessing", by equivalence: every run without output scaling has a final
    return below a uniformly random policy's (measured by the package) plus the margin (verdict EQUIV_SHARE)
    beyond the noise; against: one lies above it beyond the noise; otherwise not enough data."""
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env and not model(r).output_scaling]
        if not _rl.enough_returns(runs):
            out.append(NO_OUTPUT.unknown(env, f"no runs without output scaling with {V.MIN_EPISODES}+ episodes"))
            continue
        rs = Resampler(f"1:{env}")
        base, base_se = _rl.random_stats(env, random_returns)
        m = _rl.margin(env, random_returns)
        judged = [_rl.at_random(r, rs, random_returns) for r in runs]
        side = np.stack([j[0] for j in judged])  # (R, B)
        finals = np.stack([j[1] for j in judged])
        ses = np.array([np.hypot(j[2][0], base_se) for j in judged])
        headline = (f"final {', '.join(f'{f:.1f}' for f in finals[:, 0])}; random policy {base:.1f} +- {base_se:.1f}, "
                    f"equivalence margin +{m:.1f}")
        details = {"runs": [config_label(r) for r in runs], "final": finals[:, 0], "stderr": ses, "random": base,
                   "random_se": base_se, "margin": m}
        powers = [V.power(base + m - f, se, len(_rl.per_agent_final(r))) for r, f, se in zip(runs, finals[:, 0], ses)]
        out.append(NO_OUTPUT.decide(env, V.codes((side > 0).all(0), (side < 0).any(0)), headline, details,
                                    power=V.weakest(powers)))
    return out


def input_scaling(results, random_returns: dict | None = None) -> list[Verdict]:
    """Claim 2: with input scaling the mean return is higher beyond the noise in every pair equal otherwise
    (output scaling on: the paper compares the models that learn)."""
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env and model(r).output_scaling]
        compared = _rl.pairs(runs, "input_scaling", lambda r: model(r).family)
        out += _rl.compare_pairs(INPUT, env, compared, [_rl.AHEAD] * len(compared), True, random_returns)
    return out


def reuploading(results, random_returns: dict | None = None) -> list[Verdict]:
    """Claim 3 with its stated exception: re-uploading ahead of the baseline with the same scalings beyond
    the noise, except on Acrobot without input scaling, where it is not ahead beyond the noise; in more
    than MAJORITY of the pairs."""
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env]
        key = lambda r: (model(r).input_scaling, model(r).output_scaling)  # noqa: E731
        base = {key(r): r for r in runs if model(r).family == "skolik_baseline"}
        compared = [(r, base[key(r)]) for r in runs if model(r).family == "skolik_reuploading" and key(r) in base]
        expect = [_rl.NOT_AHEAD if (env, model(a).input_scaling) == EXCEPTION else _rl.AHEAD for a, _ in compared]
        out += _rl.compare_pairs(REUPLOAD, env, compared, expect, False, random_returns)
    return out


def reuploading_variance(results, summaries: dict) -> list[Verdict]:
    """Claim 5: per environment, every re-uploading run's peak gradient variance exceeds every baseline run's
    beyond the noise (the log ratio against the spread of its bootstrap resamples of the agents); against: a
    baseline run lies above a re-uploading run beyond the noise; otherwise not enough data."""
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env and summaries[id(r)] is not None]
        short = [config_label(r) for r in results if env_of(r) == env and summaries[id(r)] is None]
        if len({model(r).family for r in runs}) < 2:
            shorter = f" ({len(short)} runs shorter)" if short else ""
            out.append(VARIANCE.unknown(env, f"needs both families with {V.MIN_TRAIN_STEPS}+ training steps"
                                        + shorter, left_out=short))
            continue
        peaks = {id(r): summaries[id(r)]["var.peak"] for r in runs}  # (B,) each
        reup = [r for r in runs if model(r).family == "skolik_reuploading"]
        base = [r for r in runs if model(r).family != "skolik_reuploading"]
        pairs = [(a, b) for a in reup for b in base]
        gaps = np.stack([np.log(peaks[id(a)]) - np.log(peaks[id(b)]) for a, b in pairs])  # log ratios: (P, B)
        ses = np.array([V.boot_se(g) for g in gaps])
        side = V.beyond(gaps, ses[:, None])
        cells = [f"{config_label(a)} / {config_label(b)} {np.exp(g[0]):.2f}x (z {g[0] / se:+.2f})"
                 for (a, b), g, se in zip(pairs, gaps, ses)]
        headline = f"{int((side[:, 0] > 0).sum())}/{len(pairs)} re-uploading / baseline pairs above beyond the " \
                   "noise: " + "; ".join(cells)
        details = {"runs": [config_label(r) for r in runs], "peak_variance": [float(peaks[id(r)][0]) for r in runs],
                   "pairs": [[config_label(a), config_label(b)] for a, b in pairs], "log_ratio": gaps[:, 0],
                   "log_ratio_se": ses}
        power = V.weakest([V.power(g[0], se, _agents(runs[0])) for g, se in zip(gaps, ses)])
        out.append(VARIANCE.decide(env, V.codes((side > 0).all(0), (side < 0).any(0)), headline, details,
                                   power=power))
        out += _rl.left_out(VARIANCE, env, short, _rl.TOO_SHORT)
    return out


def _agents(r) -> int:
    return int(np.shape(r.metrics["returns"])[0])


# --------------------------------------------------------------------------- the notebook's text

CIRCUITS_HEADING = "The circuits: Skolik baseline and data re-uploading, 4 qubits, 5 layers"
CAPTIONS = (  # the notebook's figure sections, shown by study.notebook.show: the paper's words by its panels
    Caption("Fig. 3: returns", ("fig3_returns",),
            shows="""
            The mean return over 10 agents per episode of the Skolik baseline (the encoding once, at the start) and
            the data re-uploading model (the encoding repeated in every layer), each with trainable input scaling λ
            and trainable output scaling w_out switched on or off, on CartPole-v0 and Acrobot-v1: the baselines on
            the left, the re-uploading models on the right.
            """,
            look="""
            The paper concludes that data re-uploading, input scaling and output scaling all raise the agents'
            performance: the re-uploading models with both scalings reach CartPole-v0's maximum return of 200 in the
            fewest episodes, and models without output scaling (Q-values confined to [0, 1]) learn least. The lines
            are the mean over agents, rolling mean of 10 episodes, shaded ± one standard deviation. Colour tells the
            four scaling settings apart; the footer names the profile, the number of agents and what the shading is.
            """),
    Caption("Fig. 4: gradients", ("fig4_gradients",),
            shows="""
            For the models of Fig. 3 with trainable output scaling (the paper leaves out those without it: they do
            not learn), the mean over agents of the gradient norm (left) and the variance of that norm over agents
            (right) at every training step, up to the step where the first agent solved the environment, smoothed by
            a rolling mean of 100 steps (docs/study.md#s5).
            """,
            look="""
            No barren plateau during training: the norm and its variance stay substantial, tend to grow while the
            agents learn, and the data re-uploading models have larger gradients than the baselines.
            """),
)
CLAIMS_HEADING = "Claims 1 to 5, checked on this run"
