"""study.judging.verdict (outcomes, tables, bootstrap, statistics) and claims 8 and 10 on synthetic data."""
from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from study.judging import verdict as V
from study.judging.verdict import FAILS, HOLDS, UNKNOWN, Verdict
from study.studies import barren_plateau as bps
from study.studies import supervised as svs
from study.trainers.supervised import SupervisedConfig

_KEYS = itertools.count()


def fake_key() -> str:
    """A stand-in run's store key: distinct runs draw distinct bootstrap resamples (verdict.Resampler)."""
    return f"run-{next(_KEYS)}"

LONG = "a headline that runs well past fifty characters, so that a truncating table would cut it: END"


def test_table_never_truncates_and_marks_profiles():
    v = [Verdict("4", "Gradient norm and variance rise, peak, then fall", "CartPole-v0", HOLDS, LONG, {}, 0.97)]
    table = V.verdict_table(v, "smoke")
    for text in (str(table), table._repr_html_(), table.to_markdown()):
        assert "END" in text and "holds (97%)" in text and "not the paper's settings" in text
    assert "not the paper" not in str(V.verdict_table(v, "paper"))
    assert list(table.frame.columns) == ["claim", "paper", "numbers", "verdict"]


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
    run1, run2 = SimpleNamespace(key="run1"), SimpleNamespace(key="run2")
    w = a.weights(run1, 5)
    assert w.shape == (1 + V.th().BOOTSTRAP_RESAMPLES, 5) and np.allclose(w.sum(1), 1) and np.allclose(w[0], 0.2)
    assert np.array_equal(w, b.weights(run1, 5)) and a.weights(run1, 5) is w
    assert not np.array_equal(w, a.weights(run2, 5))  # independent between runs
    assert not np.array_equal(w, V.Resampler("other row").weights(run1, 5))  # and between rows
    x = np.arange(5.0)
    assert V.wmean(w, x)[0] == pytest.approx(2.0) and V.wvar(w, x, ddof=1)[0] == pytest.approx(np.var(x, ddof=1))


def test_resampler_weights_do_not_depend_on_the_other_runs():
    """A run's resamples are the same whichever runs were drawn before it: adding a run to a study
    leaves every other run's weights, and so their rows' robustness, unchanged."""
    alone, after_others = V.Resampler("k"), V.Resampler("k")
    for other in ("x", "y", "z"):
        after_others.weights(SimpleNamespace(key=other), 7)
    run = SimpleNamespace(key="run")
    assert np.array_equal(alone.weights(run, 5), after_others.weights(run, 5))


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
    return SimpleNamespace(config=SimpleNamespace(cost=cost), metrics={"qubits": q, "grad_norm": norms},
                           key=fake_key())


def claim8(local, global_, **kw):
    """Outcomes of claim 8's global and local-slower rows (the border row: tests/studies/test_paper_rules.py)."""
    rows = bps.claims([bp_run("local", local, **kw), bp_run("global", global_, seed=1, **kw)])
    return [v.outcome for v in rows[:2]]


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
    assert [v.outcome for v in bps.claims([bp_run("local", lambda n: 1 / n)])] == [UNKNOWN] * 3


# --------------------------------------------------------------------------- claim 10 (more in test_paper_rules.py)


def test_claim10_both_data_settings_are_their_own_rows():
    from test_paper_rules import fig10

    two = fig10()
    alls = fig10()
    for r in alls:
        r.config = SupervisedConfig(qubits=r.config.qubits, models=r.config.models, families=r.config.families,
                                    informative="all")
    v = svs.claims(two + alls)
    assert len(v) == 2 * len(svs.PARTS) and all("leaves the data open" in x.env for x in v)
    assert [x.outcome for x in v] == [HOLDS] * len(v)
    only_default = svs.claims(two)
    rest = only_default[len(svs.PARTS):]
    assert [x.outcome for x in rest] == [UNKNOWN] * len(svs.PARTS) and "informative=all" in rest[0].headline


def test_claim10_accuracy_within_the_models_noise_is_not_enough_data():
    """UQC a hair below Skolik at one n, well inside the spread over models: inconclusive, not "does not hold"."""
    from test_paper_rules import FIG10, fig10

    near = fig10(sk_val=FIG10["sk_val"][:-1] + [0.931])  # n = 12: UQC 0.93 vs Skolik 0.931
    z = np.linspace(-1, 1, 10)
    for r in near:  # a spread of +-0.05 over the models
        for key in (f"{r.config.families[0]}.val_acc", f"{r.config.families[0]}.train_acc"):
            r.metrics[key] = r.metrics[key] + 0.05 * z
    v = svs.claims(near)[0]
    assert v.outcome == UNKNOWN and v.details["val_diff"][-1] < 0 < v.details["val_stderr"][-1], v
    far = fig10(sk_val=FIG10["sk_val"][:-1] + [0.98])  # below by 0.05 with a spread of 0.005: against
    assert svs.claims(far)[0].outcome == FAILS


def test_two_sensitivity_scans_at_once_give_their_sequential_results():
    """Thresholds are data (verdict.Thresholds, judged under verdict.judging): scans in two threads never see
    each other's modified copies, and no module global is rewritten."""
    import threading
    import time

    part = V.Part("0", "a difference", "quote", "where", ("NOISE_Z",))

    def check(estimate):
        def run():
            time.sleep(0.001)  # let the other thread's scan interleave
            side = V.beyond(np.array([estimate]), np.array([1.0]))
            return [part.decide("env", V.codes(side > 0, side < 0), "h", {})]
        return run

    checks = {"a": check(2.0), "b": check(2.3)}
    sequential = {k: V.with_sensitivity(c)[0].sensitivity for k, c in checks.items()}
    assert sequential["a"]["NOISE_Z"]["flips"][0]["at"] == pytest.approx(2.0, abs=0.02)
    threaded: dict = {}
    workers = [threading.Thread(target=lambda k=k, c=c: threaded.__setitem__(k, V.with_sensitivity(c)[0].sensitivity))
               for k, c in checks.items()]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert threaded == sequential
    assert V.th() == V.Thresholds() and not hasattr(V, "NOISE_Z")
