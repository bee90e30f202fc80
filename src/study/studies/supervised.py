"""Supervised make_classification (paper Fig. 11, 12): claim 10 of docs/study.md#s9 under both data
settings, each its own rows: the paper does not say how make_classification was set up."""
from __future__ import annotations

import numpy as np

from .. import plots
from .. import verdict as V
from ..metrics import merge_metrics
from ..verdict import Resampler, Verdict
from ._panels import draw

NAME = "supervised"
PARAMS = "params/supervised.yaml"
CLAIM = "10"
FAMILIES = ("skolik_reuploading", "uqc_full")
SETTINGS = {  # informative -> how the rows are labelled
    "two": "informative=two (sklearn default; the paper leaves the data open)",
    "all": "informative=all (every feature; the paper leaves the data open)",
}
PARTS = (
    "UQC accuracy above Skolik at every n",
    f"Skolik validation accuracy below {V.SKOLIK_12Q_ACCURACY:.0%} at 12 qubits",
    "Skolik gradient norm and its variance shrink with n",
    "UQC gradient norm and variance show no clear trend in n",
)


def _metrics(results, informative: str = "two") -> dict:
    return merge_metrics([r for r in results if r.config.informative == informative])


PANELS = {
    "fig11_performance": lambda results: plots.plot_supervised_performance(_metrics(results)),
    "fig12_gradients": lambda results: plots.plot_supervised_gradients(_metrics(results)),
    "fig11_performance_informative_all": lambda results: plots.plot_supervised_performance(_metrics(results, "all")),
    "fig12_gradients_informative_all": lambda results: plots.plot_supervised_gradients(_metrics(results, "all")),
}


def _setting(panel: str) -> str:
    return "all" if panel.endswith("_informative_all") else "two"


def panels(results, out, names=None):
    """Save Fig. 11 and 12 for each data setting present (of ``names``, default all); returns the files written.
    A panel whose data setting has no runs here is skipped (its claims rows say so)."""
    present = {r.config.informative for r in results}
    names = [n for n in names or PANELS if n not in PANELS or _setting(n) in present]
    return draw(PANELS, results, out, names)


def claims(results) -> list[Verdict]:
    """Claim 10's four parts for each data setting present in results (a missing one is its own rows)."""
    out = []
    for setting, label in SETTINGS.items():
        runs = {f: r for r in results if r.config.informative == setting for f in r.config.families}
        if not runs:
            out += [V.unknown(CLAIM, p, label, f"no runs with informative={setting}") for p in PARTS]
            continue
        out += judge(runs, label, Resampler(f"{NAME}:{setting}"))
    return out


def judge(runs: dict, label: str, rs: Resampler) -> list[Verdict]:
    """The four parts from family -> run (its metrics hold ``<family>.<metric>`` (n, epochs, models))."""
    stats = {f: _stats(r, f, rs) for f, r in runs.items()}
    qubits = [int(n) for n in next(iter(runs.values())).metrics["qubits"]]
    sk, uq = stats.get("skolik_reuploading"), stats.get("uqc_full")
    out = [_accuracy(qubits, sk, uq, label), _skolik_12(qubits, sk, label)]
    for fam, part, want in ((FAMILIES[0], PARTS[2], "decrease"), (FAMILIES[1], PARTS[3], "none")):
        out.append(_trend(qubits, stats.get(fam), part, want, label))
    return out


def _stats(r, family: str, rs: Resampler) -> dict[str, np.ndarray]:
    """Per resample of the models: final train/val accuracy and their standard errors (B, n), mean val
    accuracy per epoch (B, n, E), first-epoch gradient norm mean and variance over models (B, n)."""
    m, p = r.metrics, f"{family}."
    models = m[p + "val_acc"].shape[-1]
    w = rs.weights(r, models)
    first = np.moveaxis(np.asarray(m[p + "grad_norm"], dtype=float)[:, 0, :], -1, 0)  # (models, n)
    final = {k: np.moveaxis(np.asarray(m[p + k], dtype=float)[:, -1, :], -1, 0) for k in ("val_acc", "train_acc")}
    return {
        "final_val": V.wmean(w, final["val_acc"]),
        "final_train": V.wmean(w, final["train_acc"]),
        "final_val_se": np.sqrt(V.wvar(w, final["val_acc"], ddof=1) / models),
        "final_train_se": np.sqrt(V.wvar(w, final["train_acc"], ddof=1) / models),
        "val": V.wmean(w, np.moveaxis(np.asarray(m[p + "val_acc"], dtype=float), -1, 0)),
        "norm": V.wmean(w, first),
        "var": V.wvar(w, first, ddof=1),
    }


def _accuracy(qubits, sk, uq, label: str) -> Verdict:
    if sk is None or uq is None:
        return V.unknown(CLAIM, PARTS[0], label, "needs both families")
    dv, dt = uq["final_val"] - sk["final_val"], uq["final_train"] - sk["final_train"]
    # "above" and "below" by more than the models' noise (NOISE_SIGMAS standard errors of the difference);
    # a difference within the noise at some n cannot tell
    nv = V.NOISE_SIGMAS * np.hypot(uq["final_val_se"], sk["final_val_se"])
    nt = V.NOISE_SIGMAS * np.hypot(uq["final_train_se"], sk["final_train_se"])
    ok = (dv > nv).all(-1) & (dt > nt).all(-1)
    bad = (dv < -nv).any(-1) | (dt < -nt).any(-1)
    headline = "final validation accuracy UQC - Skolik: " + ", ".join(f"n={n}: {d:+.3f}" for n, d in zip(qubits, dv[0]))
    return V.decide(CLAIM, PARTS[0], label, V.codes(ok, bad), headline,
                    {"qubits": qubits, "val_diff": dv[0], "train_diff": dt[0], "val_noise": nv[0],
                     "train_noise": nt[0]})


def _skolik_12(qubits, sk, label: str) -> Verdict:
    if sk is None or 12 not in qubits:
        return V.unknown(CLAIM, PARTS[1], label, "needs Skolik at n = 12")
    best = sk["val"][:, qubits.index(12), :].max(-1)
    ok = best < V.SKOLIK_12Q_ACCURACY
    return V.decide(CLAIM, PARTS[1], label, V.codes(ok, ~ok), f"best epoch's mean validation accuracy {best[0]:.3f}",
                    {"best_val_acc": best[0]})


def _trend(qubits, s, part: str, want: str, label: str) -> Verdict:
    """Spearman rho of n with the first-epoch norm and variance; a clear trend is |rho| >= TREND_RHO."""
    if s is None or len(qubits) < V.SPEARMAN_MIN_POINTS:
        return V.unknown(CLAIM, part, label, f"needs the family at {V.SPEARMAN_MIN_POINTS}+ values of n")
    rn, rv = np.asarray(V.spearman(qubits, s["norm"])), np.asarray(V.spearman(qubits, s["var"]))
    known = np.isfinite(rn) & np.isfinite(rv)
    if want == "decrease":
        ok = (rn <= -V.TREND_RHO) & (rv <= -V.TREND_RHO)
    else:  # no clear trend in the norm and no clear decrease of the variance (paper section 4.8)
        ok = (np.abs(rn) < V.TREND_RHO) & (rv > -V.TREND_RHO)
    headline = f"first epoch, Spearman rho with n: norm {rn[0]:+.2f}, variance {rv[0]:+.2f}"
    details = {"qubits": qubits, "rho_norm": rn[0], "rho_var": rv[0], "norm": s["norm"][0], "var": s["var"][0]}
    return V.decide(CLAIM, part, label, V.codes(known & ok, known & ~ok), headline, details)
