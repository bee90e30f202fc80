"""Qubit scaling of the full-encoding UQC (paper Fig. 9): claim 9 of docs/study.md#s9, and claim 4's
gradient trend on these runs, one row per environment."""
from __future__ import annotations

import numpy as np

from .. import plots
from .. import verdict as V
from ..verdict import Verdict
from . import _rl
from ._panels import draw
from ._rl import config_label, env_of, envs, model

NAME = "qubit_scaling"
PARAMS = "params/qubit_scaling.yaml"
PANELS = {  # the paper's Fig. 9: per environment, returns (first graph), gradient norm and variance
    "fig9_qubit_scaling": lambda results: plots.plot_runs(results, ("returns", "norm", "var"), window=10),
}
MIN_QUBIT_COUNTS = 3  # a slope with a confidence interval needs at least three n
RATES = {"norm": V.BP_RATE_NORM, "var": V.BP_RATE_VARIANCE}


def panels(results, out, names=None):
    """Save Fig. 9 (returns and gradients), or only ``names``; returns the files written."""
    return draw(PANELS, results, out, names)


def claims(results) -> list[Verdict]:
    """Claim 9 per environment, then claim 4 (gradient trend) on the same runs."""
    summaries = _rl.gradient_summaries(results, f"{NAME}:gradients")
    out = []
    for env in envs(results):
        out += same_order([r for r in results if env_of(r) == env], env, summaries)
    return out + _rl.gradient_trend("4", results, summaries)


def judge_levels(qubits, levels: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, dict]:
    """Same order in n, per resample: for norm and variance levels (B, n) the fitted slope of log level
    in n has its CI within +-SAME_ORDER_RATE_SHARE of the barren-plateau rate and max/min stays below
    SAME_ORDER_RATIO. Against: the CI lies beyond that bound or the ratio reaches it. Returns
    (holds, fails, numbers of the observed row)."""
    holds, fails, numbers = True, False, {"qubits": list(qubits)}
    for name, y in levels.items():
        with np.errstate(divide="ignore", invalid="ignore"):  # a zero level: NaN fit, neither outcome
            fit = V.linear_fits(qubits, np.log(y))
            lo, hi = fit.ci()
        bound = V.SAME_ORDER_RATE_SHARE * RATES[name]
        ratio = y.max(-1) / np.maximum(y.min(-1), 1e-300)
        holds = holds & (lo > -bound) & (hi < bound) & (ratio < V.SAME_ORDER_RATIO)
        fails = fails | (hi < -bound) | (lo > bound) | (ratio >= V.SAME_ORDER_RATIO)
        numbers[name] = {"level": y[0], "slope": fit.slope[0], "ci": [lo[0], hi[0]], "bound": bound,
                         "max_over_min": ratio[0], "r2": fit.r2[0]}
    return np.asarray(holds), np.asarray(fails), numbers


def same_order(runs, env: str, summaries: dict) -> list[Verdict]:
    """Claim 9 on one environment's runs; levels are the medians of the smoothed curves before the first stop."""
    part = "Gradient norm and variance stay of the same order as n grows"
    judged = sorted((r for r in runs if summaries[id(r)] is not None), key=lambda r: model(r).n_qubits)
    short = [config_label(r) for r in runs if summaries[id(r)] is None]
    if len(judged) < MIN_QUBIT_COUNTS:
        return [V.unknown("9", part, env, f"needs {MIN_QUBIT_COUNTS}+ qubit counts with {V.MIN_TRAIN_STEPS}+ "
                          f"training steps ({len(short)} runs shorter)", left_out=short)]
    rows = _rl.left_out("9", part, env, short, _rl.TOO_SHORT)
    qubits = [model(r).n_qubits for r in judged]
    levels = {c: np.stack([summaries[id(r)][f"{c}.median"] for r in judged], axis=-1) for c in RATES}
    holds, fails, numbers = judge_levels(qubits, levels)
    n, v = numbers["norm"], numbers["var"]
    headline = (f"log-slope per qubit: norm {n['slope']:+.3f} [{n['ci'][0]:+.3f}, {n['ci'][1]:+.3f}], "
                f"variance {v['slope']:+.3f} [{v['ci'][0]:+.3f}, {v['ci'][1]:+.3f}] (bounds +-{n['bound']:.3f}, "
                f"+-{v['bound']:.3f}); max/min {n['max_over_min']:.1f}, {v['max_over_min']:.1f}")
    return [V.decide("9", part, env, V.codes(holds, fails), headline, numbers)] + rows
