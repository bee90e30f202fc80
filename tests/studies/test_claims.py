"""RL claims (docs/study.md#s9, claims 1-7 and 9) on synthetic runs where the right verdict is known,
each weakness of the earlier checks tested at its boundary."""
from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from test_verdict import fake_key

from study.base.config import from_dict, to_dict
from study.judging import verdict as V
from study.judging.verdict import FAILS, HOLDS, UNKNOWN
from study.studies import _rl, entanglement, qubit_scaling, scaling_ablation, target_period
from study.trainers.dqn import DQNRunConfig

RANDOM = {"CartPole-v0": 22.0, "Acrobot-v1": -490.0}
CART, ACRO = "CartPole-v0", "Acrobot-v1"


def observables(env, n):
    """Valid observables for an n-qubit model on env (one per action)."""
    if env == CART:
        half = n // 2
        if n == 1:
            return ["Z0", "X0"]
        return ["".join(f"Z{q}" for q in range(half)), "".join(f"Z{q}" for q in range(half, n))]
    return {1: ["Z0", "Y0", "X0"], 2: ["Z0", "Z0Z1", "Z1"]}.get(n, ["Z0", "Z1", "Z2"])


def run(returns, env=CART, norms=None, solved=None, loss=None, target_every=1, **model):
    obs = observables(env, model.get("n_qubits", 4))
    cfg = from_dict(DQNRunConfig, {"env": env, "dqn": {"target_every": target_every},
                                   "model": {"observables": obs, **model}})
    returns = np.asarray(returns, dtype=float)
    A = returns.shape[0]
    metrics = {
        "returns": returns,
        "solved_episode": np.full(A, -1) if solved is None else np.asarray(solved),
        "grad_norm_total": np.ones((A, 10)) if norms is None else norms,
        "loss": np.ones((A, 10)) if loss is None else loss,
    }
    return SimpleNamespace(config=cfg, metrics=metrics, key=fake_key())


def flat(value, agents=4, episodes=50, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    return float(value) + noise * rng.standard_normal((agents, 1)) + np.zeros((agents, episodes))


def outcomes(verdicts, claim=None, env=None):
    return [v.outcome for v in verdicts if (claim is None or v.claim == claim) and (env is None or v.env == env)]


# --------------------------------------------------------------------------- claims 1-3


def test_no_output_scaling_per_environment():
    bad = [run(flat(20), output_scaling=False), run(flat(25), family="skolik_baseline", output_scaling=False)]
    assert outcomes(scaling_ablation.no_output_scaling(bad, RANDOM)) == [HOLDS]
    good = bad + [run(flat(150), input_scaling=False, output_scaling=False)]
    assert outcomes(scaling_ablation.no_output_scaling(good, RANDOM)) == [FAILS]
    assert outcomes(scaling_ablation.no_output_scaling([run(flat(20, episodes=5), output_scaling=False)], RANDOM)) \
        == [UNKNOWN]
    acro = [run(flat(-480), env=ACRO, output_scaling=False)]
    assert outcomes(scaling_ablation.no_output_scaling(bad + acro, RANDOM)) == [HOLDS, HOLDS]


def ablation(in_re=190, out_re=160, in_base=150, out_base=120, env=CART):
    return [
        run(flat(in_re, noise=3), env=env, family="skolik_reuploading", input_scaling=True),
        run(flat(out_re, noise=3, seed=1), env=env, family="skolik_reuploading", input_scaling=False),
        run(flat(in_base, noise=3, seed=2), env=env, family="skolik_baseline", input_scaling=True),
        run(flat(out_base, noise=3, seed=3), env=env, family="skolik_baseline", input_scaling=False),
    ]


def test_input_scaling_and_reuploading():
    runs = ablation()
    assert outcomes(scaling_ablation.input_scaling(runs, RANDOM)) == [HOLDS]
    assert outcomes(scaling_ablation.reuploading(runs, RANDOM)) == [HOLDS]
    assert outcomes(scaling_ablation.input_scaling(ablation(out_re=200), RANDOM)) == [FAILS]
    worse = ablation(in_re=10, out_re=10)
    assert outcomes(scaling_ablation.reuploading(worse, RANDOM)) == [FAILS]
    assert outcomes(scaling_ablation.reuploading(runs[:2], RANDOM)) == [UNKNOWN]


def test_silent_drop_is_its_own_row():
    """A pair where both runs stayed below the learned line is "not enough data", never folded into a "holds"."""
    runs = ablation(in_base=20, out_base=21)  # the baseline pair never learns
    rows = scaling_ablation.input_scaling(runs, RANDOM)
    assert outcomes(rows) == [HOLDS, UNKNOWN]
    assert "skolik_baseline" in rows[1].headline and "neither run is shown better than random play" in rows[1].headline
    # An environment where no pair learned gives only the "not enough data" row.
    acro = ablation(-495, -494, -493, -492, env=ACRO)
    assert outcomes(scaling_ablation.input_scaling(runs + acro, RANDOM), env=ACRO) == [UNKNOWN]


# --------------------------------------------------------------------------- claims 4, 5


def hump(T=2000, agents=4, rising=False, seed=0, peak=0.3):
    t = np.linspace(0, 1, T)
    base = t if rising else np.exp(-((t - peak) ** 2) / 0.02)
    rng = np.random.default_rng(seed)
    scale = 1 + rng.random((agents, 1)) * 2
    return 0.1 + base[None] * scale


def test_merged_vote_is_split_per_environment():
    """More CartPole curves than Acrobot ones: a merged vote says "holds" although Acrobot does the opposite."""
    cart = [run(flat(100), norms=hump(seed=s)) for s in range(3)]
    acro = [run(flat(-300), env=ACRO, norms=hump(seed=9))]  # rises then falls: not "keep rising"
    v = scaling_ablation.claims(cart + acro, RANDOM)
    trend = [x for x in v if x.claim == "4" and x.part.startswith("Gradient norm")]
    assert [(x.env, x.outcome) for x in trend] == [(CART, HOLDS), (ACRO, FAILS)]
    rising = [run(flat(-300), env=ACRO, norms=hump(rising=True))]
    assert outcomes(_rl.gradient_trend("4", rising, _rl.gradient_summaries(rising, "t")), env=ACRO) == [HOLDS]


def test_short_runs_and_peak_location():
    short = [run(flat(100), norms=hump(T=50)), run(flat(100), norms=hump(seed=1))]
    rows = _rl.gradient_trend("4", short, _rl.gradient_summaries(short, "t"))
    assert [x.outcome for x in rows] == [HOLDS, UNKNOWN, UNKNOWN]  # trend; the short run; peak location
    assert "fewer than" in rows[1].headline and "15,000" in rows[2].headline

    def peak_at(fraction):
        runs = [run(flat(100), norms=hump(T=20_000, peak=fraction, seed=s)) for s in range(2)]
        return outcomes(_rl.gradient_trend("4", runs, _rl.gradient_summaries(runs, "t")))[-1]

    assert peak_at(0.5) == HOLDS  # peak at step 10,000
    assert peak_at(0.12) == FAILS  # peak at step 2,400: outside 5,000..20,000


def test_no_expectation_declared_is_not_enough_data(monkeypatch):
    monkeypatch.delitem(_rl.EXPECTATIONS, ACRO)
    runs = [run(flat(-300), env=ACRO, norms=hump(rising=True))]
    rows = _rl.gradient_trend("4", runs, _rl.gradient_summaries(runs, "t"))
    assert outcomes(rows) == [UNKNOWN] and "EXPECTATIONS" in rows[0].headline


def test_reuploading_variance():
    big, small = hump(seed=1, agents=10) * 3, hump(seed=1, agents=10)
    runs = [run(flat(1), norms=big, family="skolik_reuploading"), run(flat(1), norms=small, family="skolik_baseline")]
    assert outcomes(scaling_ablation.reuploading_variance(runs, _rl.gradient_summaries(runs, "t"))) == [HOLDS]
    runs = [run(flat(1), norms=small, family="skolik_reuploading"), run(flat(1), norms=big, family="skolik_baseline")]
    assert outcomes(scaling_ablation.reuploading_variance(runs, _rl.gradient_summaries(runs, "t"))) == [FAILS]


# --------------------------------------------------------------------------- claim 6


def target_runs(aucs, loss_peaks, env=CART):
    out = []
    for c, auc, peak in zip([1, 500, 1000, 2500], aucs, loss_peaks):
        loss = np.ones((4, 500))
        loss[:, 200:250] = peak  # an interior peak, inside the gradients' window (the loss is read on it)
        out.append(run(flat(auc, noise=1, seed=c), env=env, norms=np.ones((4, 500)), loss=loss, target_every=c))
    return out


def test_target_period():
    """Speed, C = 1, loss, gradients; the gradient curves here are flat: no interior peak to read."""
    assert outcomes(target_period.claims(target_runs([150, 140, 100, 50], [9, 5, 3, 2]), RANDOM)) \
        == [HOLDS] * 3 + [UNKNOWN]
    assert outcomes(target_period.claims(target_runs([50, 100, 140, 150], [2, 3, 5, 9]), RANDOM)) \
        == [FAILS] * 3 + [UNKNOWN]
    assert outcomes(target_period.claims(target_runs([1, 2], [1, 2]), RANDOM)) == [UNKNOWN] * 4
    # Every C stayed below the learned line: the return parts cannot tell, the loss part still can.
    assert outcomes(target_period.claims(target_runs([20, 21, 22, 23], [9, 5, 3, 2]), RANDOM)) \
        == [UNKNOWN, UNKNOWN, HOLDS, UNKNOWN]


def test_constant_series_is_not_enough_data():
    """Spearman of a constant series is NaN: no trend either way, so not "does not hold"."""
    runs = target_runs([150, 140, 100, 50], [4, 4, 4, 4])
    for r in runs:
        r.metrics["loss"] = np.ones((4, 500))
    assert outcomes(target_period.claims(runs, RANDOM))[2] == UNKNOWN


def test_a_peak_at_the_window_edge_is_no_peak():
    """A loss still rising when the window ends has its maximum in the last EDGE_SHARE: no peak is read there,
    and with fewer than three interior peaks the loss row is not enough data, naming the C."""
    runs = target_runs([150, 140, 100, 50], [9, 5, 3, 2])
    for r in runs[:2]:
        r.metrics["loss"] = np.linspace(1, 20, 500)[None].repeat(4, 0)  # rising to the last step
    row = target_period.claims(runs, RANDOM)[2]
    assert row.outcome == UNKNOWN and "C=1, C=500" in row.headline and row.details["no_peak"] == [1, 500]


# --------------------------------------------------------------------------- claim 7


def uqc(value, fam, ent, n=2, env=CART, solved=None, noise=3.0, seed=0):
    return run(flat(value, episodes=300, noise=noise, seed=seed), env=env, solved=solved, family=fam,
               entanglement=ent, n_qubits=n)


def test_needs_entanglement_is_not_merely_better():
    """170 without CZ against 180 with it: better with CZ, yet partial encoding learns without it."""
    better = [uqc(180, "uqc_partial", True), uqc(170, "uqc_partial", False)]
    assert outcomes(entanglement.needs_entanglement(better, CART, RANDOM)) == [FAILS]
    needs = [uqc(180, "uqc_partial", True), uqc(25, "uqc_partial", False)]
    assert outcomes(entanglement.needs_entanglement(needs, CART, RANDOM)) == [HOLDS]
    neither = [uqc(24, "uqc_partial", True), uqc(25, "uqc_partial", False)]
    assert outcomes(entanglement.needs_entanglement(neither, CART, RANDOM)) == [UNKNOWN]


def test_full_encoding_rows_per_environment_no_silent_drop():
    runs = [uqc(190, "uqc_full", True), uqc(170, "uqc_full", False),
            uqc(-495, "uqc_full", True, env=ACRO), uqc(-494, "uqc_full", False, env=ACRO)]
    v = [x for x in entanglement.claims(runs, RANDOM) if x.part.startswith("Full encoding")]
    assert [(x.env, x.outcome) for x in v] == [(CART, HOLDS), (ACRO, UNKNOWN)]
    assert "too short to tell" in v[1].headline
    runs[1] = uqc(25, "uqc_full", False)
    v = [x for x in entanglement.claims(runs, RANDOM) if x.part.startswith("Full encoding")]
    assert v[0].outcome == FAILS


def test_single_qubit_solves():
    solves = run(flat(195, episodes=300), solved=[110, 105, 119, 130], family="uqc_single", n_qubits=1)
    assert entanglement.single_qubit_solves([solves]).outcome == HOLDS
    fails = run(flat(30, episodes=300), family="uqc_single", n_qubits=1)
    assert entanglement.single_qubit_solves([fails]).outcome == FAILS
    short = run(flat(30, episodes=150), family="uqc_single", n_qubits=1)
    assert entanglement.single_qubit_solves([short]).outcome == UNKNOWN


def acrobot(single, multi):
    one = run(flat(single, episodes=300, noise=10, agents=10), env=ACRO, family="uqc_single", n_qubits=1)
    many = [uqc(m, fam, True, n=n, env=ACRO, noise=10, seed=i)
            for i, (m, (fam, n)) in enumerate(zip(multi, [("uqc_full", 2), ("uqc_full", 4), ("uqc_partial", 2),
                                                          ("uqc_partial", 4)]))]
    return [one] + many


def test_needs_more_qubits_is_not_best_of_many():
    """One multi-qubit run far ahead and the rest level with the single qubit: not "needs more qubits"."""
    best_of = acrobot(-400, [-150, -402, -398, -401])
    assert entanglement.needs_more_qubits(best_of, RANDOM).outcome == UNKNOWN
    behind = acrobot(-400, [-150, -450, -460, -470])  # three trail the single qubit beyond the noise
    assert entanglement.needs_more_qubits(behind, RANDOM).outcome == FAILS
    clear = acrobot(-400, [-150, -160, -200, -170])
    assert entanglement.needs_more_qubits(clear, RANDOM).outcome == HOLDS
    within_noise = acrobot(-400, [-150, -396, -395, -160])  # two ahead, two a hair ahead: cannot tell
    assert entanglement.needs_more_qubits(within_noise, RANDOM).outcome == UNKNOWN
    none_learned = acrobot(-495, [-494, -493, -495, -494])
    assert entanglement.needs_more_qubits(none_learned, RANDOM).outcome == UNKNOWN


# --------------------------------------------------------------------------- claim 9


def test_same_order_barren_plateau_decline_does_not_hold():
    """A barren-plateau fall (norm 2^-n/2, variance 2^-n) fails; a steady 3x / 9.8x fall over n = 2..12 passes
    the max/min < 10 test and the whole-rate bound, and fails at a quarter of the rate (the sensitivity)."""
    qubits = [2, 4, 6, 8, 10, 12]
    n = np.array(qubits, dtype=float)
    plateau = {"norm": (1.5 * 2.0 ** (-n / 2))[None], "var": (1.3 * 2.0 ** -n)[None]}
    holds, fails, _ = qubit_scaling.judge_levels(qubits, plateau)
    assert not holds[0] and fails[0]
    decline = {"norm": (3.0 ** (-(n - 2) / 10))[None], "var": (9.8 ** (-(n - 2) / 10))[None]}
    holds, fails, numbers = qubit_scaling.judge_levels(qubits, decline)
    assert holds[0] and numbers["var"]["max_over_min"] < 10
    quarter = dataclasses.replace(V.th(), BP_RATE_SHARE=0.25)
    with V.judging(quarter):
        holds, fails, _ = qubit_scaling.judge_levels(qubits, decline)
    assert not holds[0] and fails[0]
    rng = np.random.default_rng(0)
    level = {"norm": (1 + 0.05 * rng.standard_normal(6))[None], "var": (1 + 0.1 * rng.standard_normal(6))[None]}
    wild = {"norm": np.array([[1, 3, 0.4, 2, 0.5, 1.5]]), "var": np.ones((1, 6))}
    with V.judging(quarter):
        holds, fails, _ = qubit_scaling.judge_levels(qubits, level)
        assert holds[0] and not fails[0]
        holds, fails, _ = qubit_scaling.judge_levels(qubits, wild)  # no trend, but too noisy to bound it
        assert not holds[0] and not fails[0]


def scaled_runs(norm_of_n, spread_of_n, qubits=(2, 4, 6, 8, 10, 12)):
    z = np.linspace(-1, 1, 6)[:, None]
    return [run(flat(100, agents=6), norms=norm_of_n(n) + spread_of_n(n) * z + np.zeros((6, 400)),
                family="uqc_full", n_qubits=n) for n in qubits]


def test_qubit_scaling_claim_on_runs():
    steady = scaled_runs(lambda n: 1.0, lambda n: 0.3)
    assert outcomes(qubit_scaling.claims(steady), claim="9") == [HOLDS]
    plateau = scaled_runs(lambda n: 2.0 ** (-n / 2), lambda n: 0.3 * 2.0 ** (-n / 2))
    assert outcomes(qubit_scaling.claims(plateau), claim="9") == [FAILS]
    assert outcomes(qubit_scaling.claims(steady[:2]), claim="9") == [UNKNOWN]


def test_random_policy_return_is_that_of_random_play():
    cart = _rl.random_policy_return(CART, n_episodes=30)
    assert 10 < cart < 40  # random CartPole episodes last about 22 steps


def test_every_verdict_has_robustness_and_is_deterministic():
    runs = ablation()
    a, b = scaling_ablation.input_scaling(runs, RANDOM), scaling_ablation.input_scaling(runs, RANDOM)
    assert a[0].robustness is not None and 0 <= a[0].robustness <= 1 and a[0].robustness == b[0].robustness
    assert a[0].label == f"holds ({a[0].robustness:.0%})"
    close = [run(flat(101, noise=30, seed=4, agents=10), family="skolik_reuploading", input_scaling=True),
             run(flat(100, noise=30, seed=5, agents=10), family="skolik_reuploading", input_scaling=False)]
    shaky = scaling_ablation.input_scaling(close, RANDOM)[0]
    assert shaky.outcome == UNKNOWN  # ten noisy agents cannot support a 1-point gap
    assert shaky.power["n_for_power"] > 100 and "agents per arm for 80% power" in shaky.verdict_text()


def test_keeps_the_config_roundtrip():
    r = run(flat(1), target_every=500)
    assert to_dict(r.config)["dqn"]["target_every"] == 500 and _rl.config_label(r).endswith("C=500")


@pytest.mark.parametrize("study", [scaling_ablation, target_period, entanglement, qubit_scaling])
def test_rl_studies_run_on_minimal_results(study):
    runs = [run(flat(20, episodes=3), family="uqc_full" if study is not scaling_ablation else "skolik_baseline")]
    v = study.claims(runs, RANDOM) if study is not qubit_scaling else study.claims(runs)
    assert v and all(x.outcome == UNKNOWN for x in v)


def test_the_loss_must_also_grow_more_stable():
    """"The loss function becomes more stable": lower peaks with C are not enough when the loss swings more after
    its peak as C grows (the spread after the peak rises with C beyond the noise: against)."""
    runs = target_runs([150, 140, 100, 50], [9, 5, 3, 2])
    swing = np.where(np.arange(200) % 2, 1.0, -1.0)  # averages out of the rolling mean, not out of the spread
    for i, r in enumerate(runs):
        r.metrics["loss"][:, 300:] = 1 + (0.05 + 0.3 * i) * swing
    row = target_period.claims(runs, RANDOM)[2]
    assert row.outcome == FAILS and "spread after the peak" in row.headline
    assert outcomes(target_period.claims(target_runs([150, 140, 100, 50], [9, 5, 3, 2]), RANDOM))[2] == HOLDS
