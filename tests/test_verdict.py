"""study.verdict (outcomes, tables, bootstrap, statistics) and claims 8 and 10 on synthetic data."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from study import verdict as V
from study.studies import barren_plateau as bps
from study.studies import supervised as svs
from study.trainers.supervised import SupervisedConfig
from study.verdict import FAILS, HOLDS, UNKNOWN, Verdict

LONG = "a headline that runs well past fifty characters, so that a truncating table would cut it: END"


def test_table_never_truncates_and_marks_profiles():
    v = [Verdict("4", "Gradient norm and variance rise, peak, then fall", "CartPole-v0", HOLDS, LONG, {}, 0.97)]
    table = V.verdict_table(v, "smoke")
    for text in (str(table), table._repr_html_(), table.to_markdown()):
        assert "END" in text and "holds (97%)" in text and "not the paper's settings" in text
    assert "not the paper" not in str(V.verdict_table(v, "paper"))
    assert list(table.frame.columns) == ["claim", "numbers", "verdict"]


def test_record_keeps_numbers_and_plain_outcome():
    v = V.decide("8", "part", "env", np.array([0, 0, 0, 1]), "h", {"x": np.array([1.0, np.nan]), "y": np.int64(3)})
    assert v.outcome == HOLDS and v.robustness == pytest.approx(2 / 3)
    rec = v.record("quick")
    assert rec["verdict"] == HOLDS and rec["verdict_label"] == "holds (67%)"
    assert rec["details"] == {"x": [1.0, None], "y": 3}
    assert rec["paper_settings"] is False and "quick" in rec["settings"]
    assert V.unknown("1", "p", "e", "why").robustness is None


def test_codes_three_outcomes():
    assert list(V.codes(np.array([True, False, False]), np.array([False, True, False]))) == [0, 1, 2]


def test_resampler_is_deterministic_within_each_run():
    a, b = V.Resampler("k"), V.Resampler("k")
    run1, run2 = object(), object()
    w = a.weights(run1, 5)
    assert w.shape == (1 + V.BOOTSTRAP_RESAMPLES, 5) and np.allclose(w.sum(1), 1) and np.allclose(w[0], 0.2)
    assert np.array_equal(w, b.weights(run1, 5)) and a.weights(run1, 5) is w
    assert not np.array_equal(w, a.weights(run2, 5))  # independent between runs
    x = np.arange(5.0)
    assert V.wmean(w, x)[0] == pytest.approx(2.0) and V.wvar(w, x, ddof=1)[0] == pytest.approx(np.var(x, ddof=1))


def test_spearman_constant_series_is_nan():
    assert V.spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1)
    assert V.spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1)
    assert np.isnan(V.spearman([1, 2, 3], [5, 5, 5]))
    assert np.isnan(V.spearman([1, 2], [1, 2]))
    rows = V.spearman([1, 2, 3], np.array([[1, 2, 3], [3, 2, 1], [2, 2, 2]]))
    assert rows[0] == pytest.approx(1) and rows[1] == pytest.approx(-1) and np.isnan(rows[2])


def test_linear_fits_and_ci():
    x = np.array([2, 4, 6, 8, 10.0])
    f = V.linear_fits(x, np.log(3.0 * np.exp(-0.5 * x)))
    assert f.slope[0] == pytest.approx(-0.5) and f.r2[0] == pytest.approx(1)
    noisy = V.linear_fits(x, -0.5 * x + np.array([0.1, -0.1, 0.2, -0.2, 0.0]))
    lo, hi = noisy.ci()
    assert lo[0] < -0.5 < hi[0]


# --------------------------------------------------------------------------- claim 8


def bp_run(cost, var_of_n, qubits=(2, 4, 6, 8, 10, 12), agents=2000, seed=0):
    rng = np.random.default_rng(seed)
    q = np.array(qubits)
    norms = 1 + rng.standard_normal((len(q), agents)) * np.sqrt(var_of_n(q))[:, None]
    return SimpleNamespace(config=SimpleNamespace(cost=cost), metrics={"qubits": q, "grad_norm": norms})


def claim8(local, global_, **kw):
    return [v.outcome for v in bps.claims([bp_run("local", local, **kw), bp_run("global", global_, seed=1, **kw)])]


def test_claim8_holds_when_global_exponential_and_local_slower():
    assert claim8(lambda n: 0.5 * n**-2.0, lambda n: np.exp(-0.7 * n)) == [HOLDS, HOLDS]


def test_claim8_exponential_must_beat_polynomial():
    """A power law in n has an exponential fit with R^2 above 0.9; the polynomial fit's R^2 is higher."""
    assert claim8(lambda n: 0.5 * n**-1.0, lambda n: n**-6.0)[0] == FAILS


def test_claim8_against_and_inconclusive():
    assert claim8(lambda n: np.exp(-0.9 * n), lambda n: np.exp(-0.3 * n))[1] == FAILS  # local falls faster
    assert claim8(lambda n: 0.5 * n**-2.0, lambda n: 0.1 + 0 * n)[0] == FAILS  # global does not decay
    # Three n (the smoke profile): too few to tell exponential from polynomial, not evidence against.
    assert claim8(lambda n: 0.5 * n**-2.0, lambda n: np.exp(-0.7 * n), qubits=(2, 4, 6))[0] == UNKNOWN
    # Equal rates within the noise: inconclusive, not "does not hold".
    assert claim8(lambda n: np.exp(-0.5 * n), lambda n: np.exp(-0.5 * n), agents=200)[1] == UNKNOWN
    assert [v.outcome for v in bps.claims([bp_run("local", lambda n: 1 / n)])] == [UNKNOWN, UNKNOWN]


# --------------------------------------------------------------------------- claim 10


def sv_run(family, informative, val, norm, spread, qubits=(2, 4, 6, 8, 10, 12), models=6, epochs=3):
    cfg = SupervisedConfig(qubits=tuple(qubits), models=models, families=(family,), informative=informative)
    Q = len(qubits)
    z = np.linspace(-1, 1, models)
    acc = np.broadcast_to(np.asarray(val, dtype=float)[:, None, None], (Q, epochs, models)) + 0.001 * z
    norms = np.asarray(norm, dtype=float)[:, None, None] + np.asarray(spread, dtype=float)[:, None, None] * z
    metrics = {"qubits": np.array(qubits), f"{family}.val_acc": acc, f"{family}.train_acc": acc + 0.01,
               f"{family}.grad_norm": np.broadcast_to(norms, (Q, epochs, models)).copy()}
    return SimpleNamespace(config=cfg, metrics=metrics)


PAPER_LIKE = dict(
    sk_val=[0.85, 0.8, 0.75, 0.72, 0.7, 0.66], uq_val=[0.9, 0.9, 0.92, 0.89, 0.91, 0.9],
    sk_norm=[0.3, 0.2, 0.15, 0.1, 0.07, 0.05], uq_norm=[0.2, 0.25, 0.18, 0.22, 0.19, 0.24],
    sk_spread=[0.1, 0.07, 0.04, 0.03, 0.02, 0.01], uq_spread=[0.05, 0.04, 0.06, 0.045, 0.055, 0.05],
)


def sv_runs(informative="two", **kw):
    d = {**PAPER_LIKE, **kw}
    return [sv_run("skolik_reuploading", informative, d["sk_val"], d["sk_norm"], d["sk_spread"]),
            sv_run("uqc_full", informative, d["uq_val"], d["uq_norm"], d["uq_spread"])]


def test_claim10_both_data_settings_are_their_own_rows():
    v = svs.claims(sv_runs("two") + sv_runs("all", sk_val=[0.9, 0.9, 0.95, 0.93, 0.92, 0.9]))
    assert len(v) == 8 and all("leaves the data open" in x.env for x in v)
    assert [x.outcome for x in v[:4]] == [HOLDS] * 4
    assert [x.outcome for x in v[4:6]] == [FAILS, FAILS]
    only_default = svs.claims(sv_runs("two"))
    assert [x.outcome for x in only_default[4:]] == [UNKNOWN] * 4 and "informative=all" in only_default[4].headline


def test_claim10_opposite_and_constant():
    opposite = dict(sk_norm=PAPER_LIKE["uq_norm"], uq_norm=PAPER_LIKE["sk_norm"], uq_spread=PAPER_LIKE["sk_spread"])
    assert [x.outcome for x in svs.claims(sv_runs(**opposite))[2:4]] == [FAILS, FAILS]
    flat = dict(sk_norm=[0.2] * 6, sk_spread=[0.05] * 6)
    assert svs.claims(sv_runs(**flat))[2].outcome == UNKNOWN  # constant series: no trend to read


def test_claim10_accuracy_within_the_models_noise_is_not_enough_data():
    """UQC a hair below Skolik at one n, well inside the spread over models: inconclusive, not "does not hold"."""
    runs = sv_runs(sk_val=[0.85, 0.8, 0.75, 0.72, 0.7, 0.901])  # n = 12: UQC 0.9 vs Skolik 0.901
    z = np.linspace(-1, 1, 6)
    for r in runs:  # a spread of +-0.05 over the models
        for key in (f"{r.config.families[0]}.val_acc", f"{r.config.families[0]}.train_acc"):
            r.metrics[key] = r.metrics[key] + 0.05 * z
    v = svs.claims(runs)[0]
    assert v.outcome == UNKNOWN and v.details["val_diff"][-1] < 0 < v.details["val_noise"][-1], v
    far = sv_runs(sk_val=[0.85, 0.8, 0.75, 0.72, 0.7, 0.95])  # below by 0.05 with a spread of 0.001: against
    assert svs.claims(far)[0].outcome == FAILS
