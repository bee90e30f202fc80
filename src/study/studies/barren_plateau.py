"""Barren plateau at initialisation (paper Fig. 9): claim 8 of docs/study.md#s9, one row per part."""
from __future__ import annotations

import numpy as np

from .. import plots
from .. import verdict as V
from ..trainers import barren_plateau as bp
from ..verdict import Resampler, Verdict
from ._panels import draw

NAME = "barren_plateau"
PARAMS = "params/barren_plateau.yaml"
CLAIM = "8"
PANELS = {"fig9_variance": lambda results: plots.plot_variance_scaling(curves(results),
                                                                       samples=results[0].config.agents)}
MIN_SLOPE_POINTS = 3  # comparing two decay rates with standard errors needs three n


def panels(results, out, names=None):
    """Save Fig. 9 (variance vs n with both fits), or only ``names``; returns the files written."""
    return draw(PANELS, results, out, names)


def by_cost(results) -> dict:
    """cost -> run, in sweep order."""
    return {r.config.cost: r for r in results}


def curves(results) -> dict[str, dict]:
    """cost -> study.trainers.barren_plateau.analyse of its run (variance per n and both fits)."""
    return {cost: bp.analyse(r.metrics) for cost, r in by_cost(results).items()}


def variance_table(results):
    """Variance over agents of the first-step gradient norm, one column per cost, rows n."""
    import pandas as pd  # heavy: loaded only for the notebook's tables

    c = curves(results)
    qubits = next(iter(c.values()))["qubits"] if c else []
    return pd.DataFrame({f"Var ({cost})": v["variance"] for cost, v in c.items()}, index=pd.Index(qubits, name="n"))


def fit_table(results):
    """Exponential and polynomial fit of each cost: slope, intercept, R^2, standard error."""
    import pandas as pd  # heavy: loaded only for the notebook's tables

    rows = [{"cost": cost, "fit": kind, **vars(v[kind])} for cost, v in curves(results).items()
            for kind in ("exponential", "polynomial") if v[kind] is not None]
    return pd.DataFrame(rows)


def claims(results) -> list[Verdict]:
    """Claim 8 from the local and global runs: global decays exponentially, local more slowly."""
    runs = by_cost(results)
    parts = ("Global-cost gradient variance decays exponentially in n",
             "Local-cost gradient variance decays more slowly than the global one")
    if "global" not in runs or "local" not in runs:
        return [V.unknown(CLAIM, p, "CartPole-v0 first step", "needs both the local and the global run") for p in parts]
    rs = Resampler(f"{NAME}:8")
    qubits, var = _resampled_variances(runs, rs)
    return [global_exponential(parts[0], qubits, var["global"]), local_slower(parts[1], qubits, var)]


def _resampled_variances(runs: dict, rs: Resampler) -> tuple[list[int], dict[str, np.ndarray]]:
    """The n where both costs have a positive variance, and per cost Var over resampled agents (B, n)."""
    var, usable = {}, None
    for cost in ("local", "global"):
        m = runs[cost].metrics
        norms = np.asarray(m["grad_norm"], dtype=float)  # (n, agents)
        var[cost] = V.wvar(rs.weights(runs[cost], norms.shape[1]), norms.T, ddof=1)
        ok = {int(n) for n, v in zip(m["qubits"], var[cost][0]) if np.isfinite(v) and v > 0}
        usable = ok if usable is None else usable & ok
    qubits = sorted(usable)
    for cost in var:
        index = [list(map(int, runs[cost].metrics["qubits"])).index(n) for n in qubits]
        var[cost] = var[cost][:, index]
    return qubits, var


def global_exponential(part: str, qubits: list[int], var: np.ndarray) -> Verdict:
    """Holds: exponential fit R^2 >= R2_MIN, its slope's CI below zero, and it beats the polynomial fit's R^2.
    Against: no decay to speak of (the CI of the decay rate lies below a quarter of the barren-plateau
    rate, the "same order" bound of claim 9) or the polynomial fit clearly better (R2_MARGIN)."""
    env = "CartPole-v0 first step"
    if len(qubits) < V.MIN_FIT_POINTS:
        return V.unknown(CLAIM, part, env, f"{len(qubits)} n with a positive variance; exponential vs polynomial "
                         f"needs {V.MIN_FIT_POINTS}", qubits=qubits)
    with np.errstate(divide="ignore", invalid="ignore"):
        e, p = V.linear_fits(qubits, np.log(var)), V.linear_fits(np.log(qubits), np.log(var))
    lo, hi = e.ci()
    holds = (e.r2 >= V.R2_MIN) & (hi < 0) & (e.r2 > p.r2)
    fails = (lo > -V.SAME_ORDER_RATE_SHARE * V.BP_RATE_VARIANCE) | (p.r2 - e.r2 > V.R2_MARGIN)
    headline = (f"rate {-e.slope[0]:.3f}/qubit [{-hi[0]:.3f}, {-lo[0]:.3f}]; R^2 exponential {e.r2[0]:.3f} vs "
                f"polynomial {p.r2[0]:.3f}")
    details = {"qubits": qubits, "variance": var[0], "exp_slope": e.slope[0], "exp_ci": [lo[0], hi[0]],
               "exp_r2": e.r2[0], "poly_slope": p.slope[0], "poly_r2": p.r2[0]}
    return V.decide(CLAIM, part, env, V.codes(holds, fails), headline, details)


def local_slower(part: str, qubits: list[int], var: dict[str, np.ndarray]) -> Verdict:
    """Holds: local decay rate below the global one by NOISE_SIGMAS combined standard errors; against:
    above it by as much; in between: not enough data."""
    env = "CartPole-v0 first step"
    if len(qubits) < MIN_SLOPE_POINTS:
        return V.unknown(CLAIM, part, env, f"{len(qubits)} n with a positive variance (need {MIN_SLOPE_POINTS})")
    with np.errstate(divide="ignore", invalid="ignore"):
        g, loc = V.linear_fits(qubits, np.log(var["global"])), V.linear_fits(qubits, np.log(var["local"]))
    se = np.hypot(np.nan_to_num(g.stderr), np.nan_to_num(loc.stderr))
    gap = loc.slope - g.slope  # > 0: local falls more slowly
    holds, fails = gap > V.NOISE_SIGMAS * se, gap < -V.NOISE_SIGMAS * se
    headline = (f"rate per qubit: local {-loc.slope[0]:.3f} +- {loc.stderr[0]:.3f}, global {-g.slope[0]:.3f} "
                f"+- {g.stderr[0]:.3f}")
    details = {"qubits": qubits, "local_variance": var["local"][0], "global_variance": var["global"][0],
               "local_rate": -loc.slope[0], "global_rate": -g.slope[0], "gap_stderr": se[0]}
    return V.decide(CLAIM, part, env, V.codes(holds, fails), headline, details)
