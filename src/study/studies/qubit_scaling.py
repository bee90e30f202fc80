"""Qubit scaling of the full-encoding UQC (paper Fig. 9): claim 9 of docs/study.md#s9, and claim 4's
gradient trend on these runs, one row per environment."""
from __future__ import annotations

import numpy as np

from ..figures import plots
from ..judging import verdict as V
from ..judging.verdict import Verdict
from ..records.metrics import steps_before_first_stop
from . import _rl
from ._panels import Caption, draw
from ._rl import config_label, env_of, envs, model

NAME = "qubit_scaling"
PARAMS = "params/qubit_scaling.yaml"
PANELS = {  # the paper's Fig. 9: per environment, returns (first graph), gradient norm and variance
    "fig9_qubit_scaling": lambda results: plots.plot_runs(results, ("returns", "norm", "var"), window=10),
}
MIN_QUBIT_COUNTS = 3  # a slope with a confidence interval needs at least three n
RATES = {"norm": V.BP_RATE_NORM, "var": V.BP_RATE_VARIANCE}
WHERE = "Sec. 4.7, Fig. 9"
LATE_STEP = 10_000  # the paper: "most noticeable after 10000 training steps"
SAME = V.Part("9", "Gradient norm and variance stay in a similar range as n grows", "Both the magnitude of the "
              "gradient and its variance behave similarly during training for all models, while also achieving a "
              "similar range of values", WHERE, ("SAME_ORDER_RATIO", "BP_RATE_SHARE", "NOISE_Z"))
LATE = V.Part("9", "Acrobot: the variance falls with n after 10k training steps", "there seems to be a decrease in "
              "the variance of the gradients for the Acrobot-v1 environment as the number of qubits increases, but "
              "this seems to be most noticeable after 10000 training steps", WHERE, ("NOISE_Z",))
SAYS = "The gradients exhibit a similar behavior to what was previously seen (Table 1)"
FALLS_LATE = "Acrobot-v1"  # where the paper sees the late decrease
FIT_NOTE = "a fit across n: more agents shrink its SE only as far as the scatter about the line is agent noise"


def panels(results, out, names=None):
    """Save Fig. 9 (returns and gradients), or only ``names``; returns the files written."""
    return draw(PANELS, results, out, names)


def claims(results) -> list[Verdict]:
    """Claim 9 per environment on a common training-step window, the Acrobot late decrease, then claim 4's
    shapes on these runs as this package's extension; each row with its threshold sensitivity."""
    return V.with_sensitivity(lambda: _claims(results))


def windows(results) -> dict[str, dict]:
    """Per environment the step windows every judged run reaches: "common" (its first W steps, W the
    shortest run's steps before the first stop), and "early" / "late" around LATE_STEP."""
    out = {}
    for env in envs(results):
        steps = [steps_before_first_stop(r.metrics) for r in results if env_of(r) == env]
        w = min((s for s in steps if s >= V.MIN_TRAIN_STEPS), default=0)
        out[env] = {"common": (0, w), "early": (0, min(LATE_STEP, w)), "late": (LATE_STEP, w)}
    return out


def _claims(results) -> list[Verdict]:
    wins = windows(results)
    summaries = _rl.gradient_summaries(results, f"{NAME}:gradients", wins)
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env]
        out += same_order(runs, env, summaries, wins[env]["common"])
        if env == FALLS_LATE:
            out.append(late_decrease(runs, env, summaries, wins[env]))
    return out + _rl.gradient_trend("4", results, summaries, extension=SAYS)


def _fit(qubits, y: np.ndarray):
    with np.errstate(divide="ignore", invalid="ignore"):  # a zero level: NaN fit, neither outcome
        return V.linear_fits(qubits, np.log(y))


def judge_levels(qubits, levels: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, dict]:
    """A similar range in n, by equivalence, per resample: for norm and variance levels (B, n) the max/min stays
    below SAME_ORDER_RATIO and the fitted log-slope in n lies within +-BP_RATE_SHARE x the barren-plateau rate
    beyond the noise (two one-sided tests, verdict.within; "these gradients remain high", Table 1). Against: the
    ratio reaches the bound or the slope lies outside the margin beyond the noise. Returns (holds, fails,
    numbers of the observed row)."""
    holds, fails, numbers = True, False, {"qubits": list(qubits)}
    for name, y in levels.items():
        fit = _fit(qubits, y)
        bound = -V.th().BP_RATE_SHARE * RATES[name]
        side = V.within(fit.slope, fit.stderr, -bound)
        ratio = y.max(-1) / np.maximum(y.min(-1), 1e-300)
        holds = holds & (side > 0) & (ratio < V.th().SAME_ORDER_RATIO)
        fails = fails | (side < 0) | (ratio >= V.th().SAME_ORDER_RATIO)
        half = V.th().NOISE_Z * fit.stderr[0]
        numbers[name] = {"level": y[0], "slope": fit.slope[0], "stderr": fit.stderr[0],
                         "interval": [fit.slope[0] - half, fit.slope[0] + half], "bound": bound,
                         "max_over_min": ratio[0], "r2": fit.r2[0]}
    return np.asarray(holds), np.asarray(fails), numbers


def _agents(runs) -> int:
    return int(np.shape(runs[0].metrics["returns"])[0])


def same_order(runs, env: str, summaries: dict, window: tuple[int, int]) -> list[Verdict]:
    """Claim 9 on one environment's runs: levels are the means of the smoothed curves over the common
    window (the first W steps every run has, so a longer run's decayed tail does not weigh in)."""
    judged = sorted((r for r in runs if summaries[id(r)] is not None), key=lambda r: model(r).n_qubits)
    short = [config_label(r) for r in runs if summaries[id(r)] is None]
    if len(judged) < MIN_QUBIT_COUNTS:
        return [SAME.unknown(env, f"needs {MIN_QUBIT_COUNTS}+ qubit counts with {V.MIN_TRAIN_STEPS}+ "
                             f"training steps ({len(short)} runs shorter)", left_out=short)]
    rows = _rl.left_out(SAME, env, short, _rl.TOO_SHORT)
    qubits = [model(r).n_qubits for r in judged]
    levels = {c: np.stack([summaries[id(r)][f"{c}.mean@common"] for r in judged], axis=-1) for c in RATES}
    holds, fails, numbers = judge_levels(qubits, levels)
    numbers["window"] = list(window)
    n, v = numbers["norm"], numbers["var"]
    headline = (f"first {window[1]:,} steps; log-slope per qubit: norm {n['slope']:+.3f} +- {n['stderr']:.3f}, "
                f"variance {v['slope']:+.3f} +- {v['stderr']:.3f} (barren-plateau bounds {n['bound']:+.3f}, "
                f"{v['bound']:+.3f}); max/min {n['max_over_min']:.1f}, {v['max_over_min']:.1f}")
    note = FIT_NOTE
    power = V.weakest([V.power(-numbers[c]["bound"] - abs(numbers[c]["slope"]), numbers[c]["stderr"], _agents(judged),
                               note=note) for c in RATES])
    return [SAME.decide(env, V.codes(holds, fails), headline, numbers, power=power)] + rows


def late_decrease(runs, env: str, summaries: dict, wins: dict) -> Verdict:
    """The log variance over the late window (LATE_STEP to the common end) falls with n beyond the noise,
    and more steeply than over the early window beyond the noise of the two slopes' difference ("most
    noticeable after 10000 training steps"); against: it rises beyond the noise, or falls less steeply than
    the early one beyond it."""
    judged = sorted((r for r in runs if summaries[id(r)] is not None), key=lambda r: model(r).n_qubits)
    if len(judged) < MIN_QUBIT_COUNTS or wins["late"][1] <= LATE_STEP:
        return LATE.unknown(env, f"needs {MIN_QUBIT_COUNTS}+ qubit counts whose runs all pass {LATE_STEP:,} steps "
                            "before the first stop")
    qubits = [model(r).n_qubits for r in judged]
    late, early = (_fit(qubits, np.stack([summaries[id(r)][f"var.mean@{w}"] for r in judged], axis=-1))
                   for w in ("late", "early"))
    side = V.beyond(late.slope, late.stderr)
    steeper = V.beyond(late.slope - early.slope, np.hypot(late.stderr, early.stderr))
    holds, fails = (side < 0) & (steeper < 0), (side > 0) | (steeper > 0)
    headline = (f"log-slope of the variance per qubit: steps {LATE_STEP:,}..{wins['late'][1]:,} "
                f"{late.slope[0]:+.3f} +- {late.stderr[0]:.3f}; before {LATE_STEP:,} {early.slope[0]:+.3f} +- "
                f"{early.stderr[0]:.3f}")
    gap_se = float(np.hypot(late.stderr[0], early.stderr[0]))
    headline += f"; late - early {late.slope[0] - early.slope[0]:+.3f} +- {gap_se:.3f}"
    details = {"qubits": qubits, "late_window": list(wins["late"]), "late_slope": late.slope[0],
               "late_stderr": late.stderr[0], "early_slope": early.slope[0], "early_stderr": early.stderr[0]}
    return LATE.decide(env, V.codes(holds, fails), headline, details,
                       power=V.weakest([V.power(x, se, _agents(judged), note=FIT_NOTE) for x, se in
                                        ((late.slope[0], late.stderr[0]), (late.slope[0] - early.slope[0], gap_se))]))


# --------------------------------------------------------------------------- the notebook's text

CIRCUITS_HEADING = "The circuit: full-encoding UQC, n = 2 to 12"
CAPTIONS = (  # the notebook's figure sections, shown by study.notebook.show: the paper's words by its panels
    Caption("Fig. 9: returns and gradients", ("fig9_qubit_scaling",),
            shows="""
            The full-encoding UQC with n = 2, 4, ..., 12 qubits, per environment: the mean return over agents per
            episode (first graph), then the mean gradient norm and its variance over agents per training step before
            the first agent solved, rolling mean of 100 steps.
            """,
            look="""
            More qubits do not stop the agents from learning. The gradients behave as in Fig. 4 and, although a
            barren plateau would make them vanish exponentially in n, they remain large as the number of qubits
            grows. Colour runs from dark (few qubits) to light-green (most qubits).
            """),
)
CLAIMS_HEADING = "Claims 4 and 9, checked on this run"
