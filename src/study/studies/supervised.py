"""Supervised make_classification (paper Fig. 10, 11): claim 10 of docs/study.md#s9 under both data
settings, each its own rows: the paper does not say how make_classification was set up."""
from __future__ import annotations

import numpy as np

from ..figures import plots
from ..judging import verdict as V
from ..judging.verdict import Resampler, Verdict
from ..records.metrics import merge_metrics
from ._panels import Caption, draw

NAME = "supervised"
PARAMS = "params/supervised.yaml"
CLAIM = "10"
FAMILIES = ("skolik_reuploading", "uqc_full")
SETTINGS = {  # informative -> how the rows are labelled
    "two": "informative=two (sklearn default; the paper leaves the data open)",
    "all": "informative=all (every feature; the paper leaves the data open)",
}
WHERE_PERF, WHERE_GRAD = "Sec. 4.8, Fig. 10", "Sec. 4.8, Fig. 11"
OUTPERFORMS = ("Interestingly, the Multi-Qubit UQC model consistently outperforms the Skolik model, achieving higher "
               "training and validation accuracies and a lower cost value")
PARTS = (
    V.Part(CLAIM, "UQC accuracy above Skolik at every n", OUTPERFORMS, WHERE_PERF, ("NOISE_Z",)),
    V.Part(CLAIM, f"Skolik validation accuracy below {V.SKOLIK_12Q_ACCURACY:.0%} at 12 qubits", "unlike what happens "
           "to the Skolik Model, where for 12 qubits the validation accuracy does not even reach 70%", WHERE_PERF,
           ("NOISE_Z",)),
    V.Part(CLAIM, "Skolik gradient norm and its variance shrink with n", "As the number of qubits increases, both "
           "metrics decrease upon initialization", WHERE_GRAD, ("NOISE_Z",)),
    V.Part(CLAIM, "UQC gradient norm and variance show no clear trend in n", "for the UQC models, there is not a clear "
           "trend in the behavior of the norm of the gradient. Moreover, while the variances across the models with "
           "different numbers of qubits behave similarly, there is not a clear decrease in the variance unlike what "
           "is seen for the Skolik models", WHERE_GRAD, ("NOISE_Z", "BP_RATE_SHARE")),
    V.Part(CLAIM, "UQC cost below Skolik at every n", OUTPERFORMS, WHERE_PERF, ("NOISE_Z",)),
    V.Part(CLAIM, "UQC accuracy does not fall as n grows", "Moreover, this performance does not decrease as the "
           "number of qubits increases", WHERE_PERF, ("NOISE_Z", "ACCURACY_SLOPE_MARGIN")),
)
READ_EPOCHS = (1, 10, 25, 50)  # the paper gives no epoch count: trends are read at these epochs and over the curve


def dataset(r) -> int:
    """The make_classification dataset a run trained on: its data seed (None: the master seed, docs/study.md#s8)."""
    return r.config.seed if r.config.data_seed is None else r.config.data_seed


def metrics(results, informative: str = "two") -> dict:
    """The metrics of the runs trained on one data setting, merged (one run per family), on the first dataset
    present (the figures show one dataset; the claims read every one)."""
    runs = [r for r in results if r.config.informative == informative]
    first = min((dataset(r) for r in runs), default=None)
    return merge_metrics([r for r in runs if dataset(r) == first])


def _figure(plot, setting: str):
    return lambda results: plot(metrics(results, setting), setting=SETTINGS[setting])


PANELS = {  # the paper's Fig. 10 (performance) and Fig. 11 (gradients), once per data setting
    f"fig{number}_{name}_{setting}": _figure(plot, setting)
    for number, name, plot in ((10, "performance", plots.plot_supervised_performance),
                               (11, "gradients", plots.plot_supervised_gradients))
    for setting in SETTINGS
}


def _setting(panel: str) -> str:
    return panel.rsplit("_", 1)[-1]


def panels(results, out, names=None):
    """Save Fig. 10 and 11 for each data setting present (of ``names``, default all); returns the files written.
    A panel whose data setting has no runs here is skipped (its claims rows say so)."""
    present = {r.config.informative for r in results}
    names = [n for n in names or PANELS if n not in PANELS or _setting(n) in present]
    return draw(PANELS, results, out, names)


def claims(results) -> list[Verdict]:
    """Claim 10's parts for each data setting present in results (a missing one is its own rows), each row
    with its threshold sensitivity."""
    return V.with_sensitivity(lambda: _claims(results))


def _claims(results) -> list[Verdict]:
    out = []
    for setting, label in SETTINGS.items():
        runs: dict[str, dict[int, object]] = {}
        for r in results:
            if r.config.informative == setting:
                for f in r.config.families:
                    runs.setdefault(f, {})[dataset(r)] = r
        if not runs:
            out += [p.unknown(label, f"no runs with informative={setting}") for p in PARTS]
            continue
        out += judge(runs, label, Resampler(f"{NAME}:{setting}"))
    return out


def judge(runs: dict, label: str, rs: Resampler) -> list[Verdict]:
    """The parts from family -> dataset -> run (its metrics hold ``<family>.<metric>`` (n, epochs, models)),
    every family read on the datasets all families share."""
    shared = sorted(set.intersection(*(set(by) for by in runs.values())))
    stats = {f: _pool([_stats(by[d], f, rs) for d in shared]) for f, by in runs.items()}
    qubits = [int(n) for n in next(iter(runs.values()))[shared[0]].metrics["qubits"]]
    sk, uq = stats.get("skolik_reuploading"), stats.get("uqc_full")
    return [_above(PARTS[0], qubits, sk, uq, label, ("val", "train"), +1), _skolik_12(qubits, sk, label),
            _trend(qubits, sk, PARTS[2], "decrease", label), _trend(qubits, uq, PARTS[3], "none", label),
            _above(PARTS[4], qubits, sk, uq, label, ("val_mse", "mse"), -1), _no_drop(qubits, uq, label)]


def _epochs(total: int) -> list[int]:
    return [e for e in READ_EPOCHS if e <= total]


def _stats(r, family: str, rs: Resampler) -> dict[str, np.ndarray]:
    """Per resample of the models: final metrics and their standard errors (B, n), mean validation accuracy
    and its SE per epoch (B, n, E), mean gradient norm per epoch (B, n, E) and the plotted per-step variance
    over models per epoch (n, E; computed in training, so the same in every resample)."""
    m, p = r.metrics, f"{family}."
    models = m[p + "val_acc"].shape[-1]
    w = rs.weights(r, models)
    per_model = {k: np.moveaxis(np.asarray(m[p + k], dtype=float), -1, 0) for k in ("val_acc", "train_acc",
                                                                                      "mse", "val_mse", "grad_norm")}
    out = {}
    for k in ("val", "train", "mse", "val_mse"):
        x = per_model["val_acc" if k == "val" else "train_acc" if k == "train" else k][:, :, -1]
        out[k], out[k + "_se"] = V.wmean(w, x), np.sqrt(V.wvar(w, x, ddof=1) / models)
    out["val_curve"] = V.wmean(w, per_model["val_acc"])
    out["val_curve_se"] = np.sqrt(V.wvar(w, per_model["val_acc"], ddof=1) / models)
    out["norm"] = V.wmean(w, per_model["grad_norm"])
    out["var"] = np.asarray(m[p + "grad_norm_var"], dtype=float)
    if p + "grad_norm_body" in m:  # the norm without w_out (runs recorded after it was added)
        out["body"] = V.wmean(w, np.moveaxis(np.asarray(m[p + "grad_norm_body"], dtype=float), -1, 0))
        out["body_var"] = np.asarray(m[p + "grad_norm_body_var"], dtype=float)
    out["models"] = models
    return out


def _pool(per: list[dict]) -> dict:
    """One family's statistics over D datasets: the mean over datasets of each one's mean over models. With
    D >= 2 every SE is the spread of the dataset means (sd / sqrt(D): the models' and the data's variance
    together); with one dataset, the models' SE. ``each`` keeps the per-dataset statistics (paired contrasts)."""
    if len(per) == 1:
        return {**per[0], "datasets": 1, "each": per}
    out = {"datasets": len(per), "each": per, "models": per[0]["models"]}
    for k in ("val", "train", "mse", "val_mse", "val_curve"):
        x = np.stack([p[k] for p in per])
        out[k], out[k + "_se"] = x.mean(0), x.std(0, ddof=1) / np.sqrt(len(per))
    for k in ("norm", "var", "body", "body_var"):
        if all(k in p for p in per):
            out[k] = np.mean([p[k] for p in per], axis=0)
    return out


def _contrast(sk: dict, uq: dict, k: str, sign: int) -> tuple[np.ndarray, np.ndarray]:
    """UQC minus Skolik on statistic k (times sign) and its SE, per resample and n: paired by dataset over D >= 2
    datasets (sd of the per-dataset differences / sqrt(D)), else the two model SEs combined."""
    if uq["datasets"] > 1:
        d = np.stack([sign * (u[k] - s[k]) for u, s in zip(uq["each"], sk["each"])])
        return d.mean(0), d.std(0, ddof=1) / np.sqrt(len(d))
    return sign * (uq[k] - sk[k]), np.hypot(uq[k + "_se"], sk[k + "_se"])


def _above(part: V.Part, qubits, sk, uq, label: str, keys: tuple[str, str], sign: int) -> Verdict:
    """UQC above (sign +1) or below (-1) Skolik beyond the noise at every n on both metrics of ``keys``, with
    per-n intervals over datasets and models (:func:`_contrast`); against: the reverse beyond the noise at some
    n; otherwise not enough data."""
    if sk is None or uq is None:
        return part.unknown(label, "needs both families")
    sides, powers, details = [], [], {"qubits": qubits, "datasets": uq["datasets"]}
    for k in keys:
        d, se = _contrast(sk, uq, k, sign)
        sides.append(V.beyond(d, se))
        powers += [V.power(x, y, uq["models"], "models per arm") for x, y in zip(d[0], se[0])]
        details[f"{k}_diff"], details[f"{k}_stderr"] = sign * d[0], se[0]
    ok = np.all([(s > 0).all(-1) for s in sides], axis=0)
    bad = np.any([(s < 0).any(-1) for s in sides], axis=0)
    d0 = details[f"{keys[0]}_diff"]
    headline = f"final {keys[0]} UQC - Skolik: " + ", ".join(
        f"n={n}: {d:+.3f} ({'+' if s > 0 else '-' if s < 0 else '='})" for n, d, s in zip(qubits, d0, sides[0][0]))
    headline += f"; {keys[1]} beyond the noise at {int((sides[1][0] != 0).sum())}/{len(qubits)} n"
    headline += _over(uq)
    return part.decide(label, V.codes(ok, bad), headline, details, power=V.weakest(powers))


def _over(s: dict) -> str:
    """The headline's note of how many datasets a row's intervals span."""
    return f"; over {s['datasets']} datasets (data seeds), SE over datasets and models" if s["datasets"] > 1 else ""


def _skolik_12(qubits, sk, label: str) -> Verdict:
    """The best epoch's mean validation accuracy at 12 qubits lies below the paper's 70% beyond the noise."""
    if sk is None or 12 not in qubits:
        return PARTS[1].unknown(label, "needs Skolik at n = 12")
    i = qubits.index(12)
    best_epoch = sk["val_curve"][0, i].argmax()
    best, se = sk["val_curve"][:, i, best_epoch], sk["val_curve_se"][:, i, best_epoch]
    side = V.beyond(best, se, V.SKOLIK_12Q_ACCURACY)
    return PARTS[1].decide(label, V.codes(side < 0, side > 0),
                           f"best epoch ({best_epoch + 1}) mean validation accuracy {best[0]:.3f} +- {se[0]:.3f}"
                           + _over(sk),
                           {"best_val_acc": best[0], "stderr": se[0], "epoch": int(best_epoch) + 1},
                           power=V.power(best[0] - V.SKOLIK_12Q_ACCURACY, se[0], sk["models"], "models"))


def _read(s, key: str) -> dict[str, np.ndarray]:
    """A per-epoch statistic (B, n, E) or (n, E) at each read epoch and averaged over the curve: name -> (B, n)."""
    x = np.asarray(s[key], dtype=float)
    x = x if x.ndim == 3 else np.broadcast_to(x, (len(s["norm"]),) + x.shape)
    out = {f"epoch {e}": x[:, :, e - 1] for e in _epochs(x.shape[-1])}
    out["whole curve"] = x.mean(-1)
    return out


def _trend(qubits, s, part: V.Part, want: str, label: str) -> Verdict:
    """Spearman rho of n with the mean gradient norm and the plotted per-step variance, under the noise
    rule (verdict.rank_trend). "decrease" (Skolik, "upon initialization"): read at epoch 1, the other
    epochs shown; "none" (UQC, throughout training), by equivalence: the log-slope in n of the norm within
    +-BP_RATE_SHARE x its barren-plateau rate and the variance's not below -BP_RATE_SHARE x its rate, at every
    read epoch and over the whole curve, holds; outside the margin beyond the noise at every one is against;
    mixed (the verdict depends on an epoch the paper does not give) is not enough data."""
    if s is None or len(qubits) < V.SPEARMAN_MIN_POINTS:
        return part.unknown(label, f"needs the family at {V.SPEARMAN_MIN_POINTS}+ values of n")
    norms, vars_ = _read(s, "norm"), _read(s, "var")
    rho = {w: (V.rank_trend(qubits, norms[w]), V.rank_trend(qubits, vars_[w])) for w in norms}
    if want == "decrease":
        (rn, sn), (rv, sv) = rho["epoch 1"]
        ok, bad = (sn < 0) & (sv < 0), (sn > 0) | (sv > 0)
    else:  # "no clear trend", by equivalence, as claim 9 reads "a similar range": the log-slope in n of the norm
        # within +-BP_RATE_SHARE x its barren-plateau rate, and the variance's not below -that x its rate
        flat, clear, slopes = [], [], []
        for w in norms:
            fn, fv = (V.linear_fits(qubits, np.log(np.maximum(x[w], 1e-300))) for x in (norms, vars_))
            mn, mv = V.th().BP_RATE_SHARE * V.BP_RATE_NORM, V.th().BP_RATE_SHARE * V.BP_RATE_VARIANCE
            en, ev = V.within(fn.slope, fn.stderr, mn), V.not_below(fv.slope, fv.stderr, mv)
            flat.append((en > 0) & (ev > 0))
            clear.append((en < 0) | (ev < 0))
            slopes.append(f"{w} {fn.slope[0]:+.3f} +- {fn.stderr[0]:.3f} / {fv.slope[0]:+.3f} +- {fv.stderr[0]:.3f}")
        ok, bad = np.all(flat, axis=0), np.all(clear, axis=0)
    headline = "Spearman with n, norm / variance: " + "; ".join(
        f"{w} {rn[0]:+.2f} / {rv[0]:+.2f}" for w, ((rn, _), (rv, _)) in rho.items())
    if want == "none":
        headline = (f"log-slope per qubit, norm / variance (margins +-{mn:.3f} / -{mv:.3f}): " + "; ".join(slopes)
                    + "; " + headline)
    details = {"qubits": qubits, **{f"rho_norm {w}": rn[0] for w, ((rn, _), _) in rho.items()},
               **{f"rho_var {w}": rv[0] for w, (_, (rv, _)) in rho.items()},
               "norm epoch 1": norms["epoch 1"][0], "var epoch 1": vars_["epoch 1"][0]}
    if "body" in s:  # the second series, without the output weight: shown, not judged
        body = {name: _read(s, key) for name, key in (("norm", "body"), ("var", "body_var"))}
        for name, x in body.items():
            details.update({f"rho_{name}_without_w_out {w}": V.rank_trend(qubits, x[w])[0][0] for w in x})
        headline += ("; without w_out (not judged), epoch 1 " + " / ".join(
            f"{V.rank_trend(qubits, body[name]['epoch 1'])[0][0]:+.2f}" for name in ("norm", "var")))
    else:
        details["without_w_out"] = "not recorded by these runs (study.trainers.supervised grad_norm_body)"
    (rn, _), (rv, _) = rho["epoch 1"]
    power = V.weakest([V.rank_power(r[0], len(qubits), "values of n") for r in (rn, rv)])
    return part.decide(label, V.codes(ok, bad), headline, details, power=power)


def _no_drop(qubits, uq, label: str) -> Verdict:
    """UQC's final validation accuracy does not fall as n grows, by non-inferiority: the fitted accuracy slope
    per qubit lies above -ACCURACY_SLOPE_MARGIN beyond the noise (the fit's SE and its bootstrap spread over
    models together); against: below it beyond the noise."""
    part = PARTS[5]
    if uq is None or len(qubits) < V.SPEARMAN_MIN_POINTS:
        return part.unknown(label, f"needs UQC at {V.SPEARMAN_MIN_POINTS}+ values of n")
    fit = V.linear_fits(qubits, uq["val"])
    spread = V.boot_se(fit.slope) if uq["datasets"] == 1 else float(
        np.std([V.linear_fits(qubits, e["val"]).slope[0] for e in uq["each"]], ddof=1) / np.sqrt(uq["datasets"]))
    se = np.hypot(np.nan_to_num(fit.stderr[0]), np.nan_to_num(spread))
    m = V.th().ACCURACY_SLOPE_MARGIN
    side = V.not_below(fit.slope, se, m)
    headline = (f"UQC final validation accuracy, slope per qubit {fit.slope[0]:+.4f} +- {se:.4f} (margin -{m:.3f}): "
                + ", ".join(f"n={n}: {a:.3f}" for n, a in zip(qubits, uq["val"][0])) + _over(uq))
    return part.decide(label, V.codes(side > 0, side < 0), headline,
                       {"qubits": qubits, "slope": fit.slope[0], "stderr": se, "margin": m, "val_acc": uq["val"][0]},
                       power=V.power(fit.slope[0] + m, se, uq["models"], "models",
                                     note="a fit across n: more models shrink only the agent part of its SE"))


# --------------------------------------------------------------------------- the notebook's text

CIRCUITS_HEADING = "The circuits: Skolik data re-uploading and full-encoding UQC, n = 2 to 12"
CAPTIONS = (  # the notebook's figure sections, shown by study.notebook.show: the paper's words by its panels
    Caption("Fig. 10: accuracy and MSE", ("fig10_performance_two", "fig10_performance_all"),
            shows="""
            Training accuracy, validation accuracy and the MSE cost per epoch of the Skolik data re-uploading model
            and the full-encoding multi-qubit UQC on a binary classification problem with n features on n qubits,
            one line per n; once per data setting (`informative=two`, sklearn's default, and `informative=all`),
            each named above its panels.
            """,
            look="""
            The UQC reaches higher accuracies than the Skolik model, and its accuracies do not fall as the number of
            qubits grows. Colour runs from dark (few qubits) to light-green (most qubits).
            """),
    Caption("Fig. 11: gradients", ("fig11_gradients_two", "fig11_gradients_all"),
            shows="""
            The mean gradient norm over models and its variance over models per epoch, for the same models and n.
            """,
            look="""
            Without moving targets the gradients do not grow during training as they do in Deep Q-Learning (Fig. 4,
            9): the paper concludes that the moving targets contribute to the large gradients found while training
            the RL agents.
            """),
)
CLAIMS_HEADING = "Claim 10, checked on this run"
