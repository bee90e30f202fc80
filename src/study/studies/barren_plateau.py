"""Barren plateau at initialisation (paper Fig. 8): claim 8 of docs/study.md#s9, one row per part."""
from __future__ import annotations

import numpy as np

from ..figures import plots
from ..judging import verdict as V
from ..judging.verdict import Resampler, Verdict
from ..trainers import barren_plateau as bp
from ._panels import Caption, draw

NAME = "barren_plateau"
PARAMS = "params/barren_plateau.yaml"
CLAIM = "8"
PANELS = {"fig8_first_step_variance": lambda results: plots.plot_variance_scaling(curves(results),
                                                                                  samples=results[0].config.agents)}
MIN_SLOPE_POINTS = 3  # comparing two decay rates with standard errors needs three n


def panels(results, out, names=None):
    """Save Fig. 8 (variance vs n with both fits), or only ``names``; returns the files written."""
    return draw(PANELS, results, out, names)


def by_cost(results) -> dict:
    """cost -> run, in sweep order."""
    return {r.config.cost: r for r in results}


def curves(results) -> dict[str, dict]:
    """cost -> study.trainers.barren_plateau.analyse of its run (variance per n and both fits)."""
    return {cost: bp.analyse(r.metrics) for cost, r in by_cost(results).items()}


def variance_table(results):
    """Variance over agents of the first-step gradient norm, one column per cost, rows n."""
    import pandas as pd  # 0.7 s in study reproduce's own process: only the notebook's tables

    c = curves(results)
    qubits = next(iter(c.values()))["qubits"] if c else []
    return pd.DataFrame({f"Var ({cost})": v["variance"] for cost, v in c.items()}, index=pd.Index(qubits, name="n"))


def fit_table(results):
    """Exponential and polynomial fit of each cost: slope, intercept, R^2, standard error."""
    import pandas as pd  # 0.7 s in study reproduce's own process: only the notebook's tables

    rows = [{"cost": cost, "fit": kind, **vars(v[kind])} for cost, v in curves(results).items()
            for kind in ("exponential", "polynomial") if v[kind] is not None]
    return pd.DataFrame(rows)


WHERE = "Sec. 4.7, Fig. 8"
ENV = "CartPole-v0 first step"
GLOBAL = V.Part(CLAIM, "Global-cost gradient variance decays exponentially in n", "When a global cost function is "
                "used, the variance decays exponentially with the number of qubits", WHERE,
                ("R2_MIN", "R2_MARGIN", "NOISE_Z", "NO_DECAY_SHARE"))
LOCAL_QUOTE = ("for a local cost function (the one used throughout this work for the QRL agents), it seems to decay "
               "in a regime on the border of polynomial to exponential (as indicated by the R2 error on the fit)")
SLOWER = V.Part(CLAIM, "Local-cost gradient variance decays more slowly than the global one", LOCAL_QUOTE, WHERE,
                ("NOISE_Z",))
BORDER = V.Part(CLAIM, "Local cost on the border of polynomial and exponential decay", LOCAL_QUOTE, WHERE,
                ("NOISE_Z", "R2_MARGIN"))
FIT_NOTE = "a fit across n: more agents shrink its SE only as far as the scatter about the line is agent noise"


def claims(results) -> list[Verdict]:
    """Claim 8 from the local and global runs: global decays exponentially, local more slowly and on the
    border of the two fits; each row with its threshold sensitivity."""
    return V.with_sensitivity(lambda: _claims(results))


def _claims(results) -> list[Verdict]:
    runs = by_cost(results)
    if "global" not in runs or "local" not in runs:
        return [p.unknown(ENV, "needs both the local and the global run") for p in (GLOBAL, SLOWER, BORDER)]
    rs = Resampler(f"{NAME}:8")
    qubits, var = _resampled_variances(runs, rs)
    agents = int(np.shape(runs["global"].metrics["grad_norm"])[1])
    return [global_exponential(qubits, var["global"], agents), local_slower(qubits, var, agents),
            local_border(qubits, var)]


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


def _fits(qubits, var: np.ndarray):
    with np.errstate(divide="ignore", invalid="ignore"):
        return V.linear_fits(qubits, np.log(var)), V.linear_fits(np.log(qubits), np.log(var))


def global_exponential(qubits: list[int], var: np.ndarray, agents: int) -> Verdict:
    """Holds: the exponential fit has R^2 >= R2_MIN, a slope below zero beyond the noise, and beats the
    polynomial fit's R^2. Against: a decay rate below NO_DECAY_SHARE of the barren-plateau rate beyond
    the noise (no decay to speak of), or the polynomial fit clearly better (R2_MARGIN)."""
    if len(qubits) < V.MIN_FIT_POINTS:
        return GLOBAL.unknown(ENV, f"{len(qubits)} n with a positive variance; exponential vs polynomial needs "
                              f"{V.MIN_FIT_POINTS}", qubits=qubits)
    e, p = _fits(qubits, var)
    side = V.beyond(e.slope, e.stderr)
    holds = (e.r2 >= V.th().R2_MIN) & (side < 0) & (e.r2 > p.r2)
    slow = V.beyond(e.slope, e.stderr, -V.th().NO_DECAY_SHARE * V.BP_RATE_VARIANCE) > 0
    fails = slow | (p.r2 - e.r2 > V.th().R2_MARGIN)
    headline = (f"rate {-e.slope[0]:.3f} +- {e.stderr[0]:.3f} per qubit; R^2 exponential {e.r2[0]:.3f} vs "
                f"polynomial {p.r2[0]:.3f}")
    details = {"qubits": qubits, "variance": var[0], "exp_slope": e.slope[0], "exp_stderr": e.stderr[0],
               "exp_r2": e.r2[0], "poly_slope": p.slope[0], "poly_r2": p.r2[0]}
    return GLOBAL.decide(ENV, V.codes(holds, fails), headline, details,
                         power=V.power(e.slope[0], e.stderr[0], agents, "agents", note=FIT_NOTE))


def local_slower(qubits: list[int], var: dict[str, np.ndarray], agents: int) -> Verdict:
    """Holds: the local decay rate lies below the global one beyond the noise (combined standard errors);
    against: above it beyond the noise; in between: not enough data."""
    if len(qubits) < MIN_SLOPE_POINTS:
        return SLOWER.unknown(ENV, f"{len(qubits)} n with a positive variance (need {MIN_SLOPE_POINTS})")
    (g, _), (loc, _) = _fits(qubits, var["global"]), _fits(qubits, var["local"])
    se = np.hypot(np.nan_to_num(g.stderr), np.nan_to_num(loc.stderr))
    gap = loc.slope - g.slope  # > 0: local falls more slowly
    side = V.beyond(gap, se)
    headline = (f"rate per qubit: local {-loc.slope[0]:.3f} +- {loc.stderr[0]:.3f}, global {-g.slope[0]:.3f} "
                f"+- {g.stderr[0]:.3f}")
    details = {"qubits": qubits, "local_variance": var["local"][0], "global_variance": var["global"][0],
               "local_rate": -loc.slope[0], "global_rate": -g.slope[0], "gap_stderr": se[0]}
    return SLOWER.decide(ENV, V.codes(side > 0, side < 0), headline, details,
                         power=V.power(gap[0], se[0], agents, "agents", note=FIT_NOTE))


def local_border(qubits: list[int], var: dict[str, np.ndarray]) -> Verdict:
    """"On the border of polynomial and exponential decay, as indicated by the R2 error on the fit", read as the
    sentence says: for the local cost, neither fit describes the decay better. Holds when the exponential fit's
    R^2 lead over the polynomial one lies within +-R2_MARGIN beyond the noise (the spread of its bootstrap
    resamples; an equivalence test); against: one fit leads by more than R2_MARGIN beyond the noise. The global
    cost's lead is shown beside it. Not a comparison of arms: no power figure."""
    if len(qubits) < V.MIN_FIT_POINTS:
        return BORDER.unknown(ENV, f"{len(qubits)} n with a positive variance (need {V.MIN_FIT_POINTS})")
    (ge, gp), (le, lp) = _fits(qubits, var["global"]), _fits(qubits, var["local"])
    lead = le.r2 - lp.r2  # > 0: the exponential fit describes the local decay better
    key = ("border_se", tuple(qubits), round(float(lead[0]), 6))  # a sensitivity scan has no resamples: keep the SE
    se = V.memoized(key, lambda: V.boot_se(lead))
    side = V.within(lead, se, V.th().R2_MARGIN)
    better = "exponential" if lead[0] > 0 else "polynomial"
    headline = (f"local R^2 exponential {le.r2[0]:.3f} vs polynomial {lp.r2[0]:.3f}: {better} ahead by "
                f"{abs(lead[0]):.3f} +- {se:.3f} (border: within +-{V.th().R2_MARGIN:.2f}); global {ge.r2[0]:.3f} / "
                f"{gp.r2[0]:.3f}")
    return BORDER.decide(ENV, V.codes(side > 0, side < 0), headline,
                         {"qubits": qubits, "local_exp_r2": le.r2[0], "local_poly_r2": lp.r2[0],
                          "global_exp_r2": ge.r2[0], "global_poly_r2": gp.r2[0], "local_lead": lead[0], "stderr": se,
                          "margin": V.th().R2_MARGIN})


# --------------------------------------------------------------------------- the notebook's text

CIRCUITS_HEADING = "The circuit: full-encoding UQC at initialisation, n = 2 to 16"
CAPTIONS = (  # the notebook's figure sections, shown by study.notebook.show: the paper's words by its panels
    Caption("Fig. 8: variance vs number of qubits", ("fig8_first_step_variance",),
            shows="""
            The variance, over 1000 uniformly sampled parameter sets spanning the whole Hilbert space, of the norm
            of the gradient at the first training step, against the number of qubits n, for a global cost and a
            local cost (log scale, with an exponential fit, log Var linear in n, and a polynomial fit, log Var
            linear in log n).
            """,
            look="""
            The global-cost variance decays exponentially with n (a barren plateau at initialisation); the
            local-cost variance decays on the border between polynomial and exponential. Compare with Fig. 9, where
            the gradients during training stay large.
            """,
            tables=("variance_table",)),
    Caption("Fits", (), level=3, tables=("fit_table",)),
)
CLAIMS_HEADING = "Claim 8, checked on this run"
