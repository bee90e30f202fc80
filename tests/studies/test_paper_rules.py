"""The paper passes its own rules (docs/study.md#s9): for every claim, synthetic data shaped as the paper
describes them give "holds", the mirrored data "does not hold", and flat noise "not enough data"."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from test_claims import ACRO, CART, RANDOM, flat, hump, run
from test_verdict import bp_run, fake_key

from study.judging import verdict as V
from study.judging.verdict import FAILS, HOLDS, UNKNOWN
from study.studies import barren_plateau, entanglement, qubit_scaling, scaling_ablation, supervised, target_period
from study.trainers.supervised import SupervisedConfig


def main(verdicts, claim=None, env=None):
    """Outcomes of the rows that judge data (not the left-out rows), optionally of one claim / environment."""
    return [v.outcome for v in verdicts if "left_out" not in v.details and (claim is None or v.claim == claim)
            and (env is None or v.env == env)]


def noisy(value, agents=10, episodes=300, noise=40.0, seed=0):
    """Returns whose agents scatter by ``noise`` around ``value``: differences of a few points stay within it."""
    return flat(value, agents=agents, episodes=episodes, noise=noise, seed=seed)


# --------------------------------------------------------------------------- claims 1-3 (Fig. 3)


def fig3(env, reup, base, noise=3.0):
    """Eight models of Fig. 3: final returns by (input scaling, output scaling), re-uploading and baseline."""
    out = []
    for fam, values in (("skolik_reuploading", reup), ("skolik_baseline", base)):
        for (i, o), v in values.items():
            out.append(run(flat(v, agents=10, noise=noise, seed=len(out)), env=env, family=fam, input_scaling=i,
                           output_scaling=o))
    return out


CART_PAPER = ({(True, True): 190, (False, True): 160, (True, False): 15, (False, False): 14},
              {(True, True): 150, (False, True): 120, (True, False): 12, (False, False): 13})
# Acrobot: re-uploading ahead with input scaling, behind without it (the paper's exception)
ACRO_PAPER = ({(True, True): -150, (False, True): -260, (True, False): -495, (False, False): -496},
              {(True, True): -220, (False, True): -230, (True, False): -494, (False, False): -497})


def test_claim1_poor_without_output_scaling():
    paper = fig3(CART, *CART_PAPER)
    assert main(scaling_ablation.no_output_scaling(paper, RANDOM)) == [HOLDS]
    mirrored = fig3(CART, {(True, False): 180, (False, False): 170}, {(True, False): 175, (False, False): 160})
    assert main(scaling_ablation.no_output_scaling(mirrored, RANDOM)) == [FAILS]
    line = 22 + V.th().EQUIV_SHARE * (195 - 22)  # flat noise around random play + the margin cannot tell
    rows = [run(noisy(line, seed=s), output_scaling=False, input_scaling=bool(s)) for s in range(2)]
    assert main(scaling_ablation.no_output_scaling(rows, RANDOM)) == [UNKNOWN]


def test_claim2_input_scaling_consistently_ahead():
    assert main(scaling_ablation.input_scaling(fig3(CART, *CART_PAPER), RANDOM)) == [HOLDS]
    reup, base = CART_PAPER
    swap = lambda d: {(not i, o): v for (i, o), v in d.items()}  # noqa: E731
    assert main(scaling_ablation.input_scaling(fig3(CART, swap(reup), swap(base)), RANDOM)) == [FAILS]
    same = {(i, o): 150 for i in (True, False) for o in (True, False)}
    assert main(scaling_ablation.input_scaling(fig3(CART, same, same, noise=40), RANDOM)) == [UNKNOWN]


def test_claim3_reuploading_ahead_with_the_stated_exception():
    cart, acro = fig3(CART, *CART_PAPER), fig3(ACRO, *ACRO_PAPER)
    rows = scaling_ablation.reuploading(cart + acro, RANDOM)
    assert main(rows, env=CART) == [HOLDS] and main(rows, env=ACRO) == [HOLDS]
    acro_row = next(v for v in rows if v.env == ACRO and "left_out" not in v.details)
    assert "exception: agrees" in acro_row.headline  # the pair without input scaling trails, as the paper says
    mirrored = fig3(ACRO, ACRO_PAPER[1], ACRO_PAPER[0])  # baseline ahead with input scaling, re-uploading without
    assert main(scaling_ablation.reuploading(mirrored, RANDOM)) == [FAILS]
    same = {(i, o): 120 for i in (True, False) for o in (True, False)}
    assert main(scaling_ablation.reuploading(fig3(CART, same, same, noise=40), RANDOM)) == [UNKNOWN]


# --------------------------------------------------------------------------- claims 4, 5 (Fig. 4)


def test_claim4_cartpole_peaks_near_10k_acrobot_keeps_rising():
    paper = ([run(flat(150), norms=hump(T=20_000, peak=0.5, seed=s)) for s in range(2)]
             + [run(flat(-300), env=ACRO, norms=hump(T=20_000, rising=True, seed=s)) for s in range(2)])
    rows = scaling_ablation.claims(paper, RANDOM)
    assert main(rows, claim="4") == [HOLDS, HOLDS, HOLDS]  # CartPole shape, its peak location, Acrobot
    mirrored = ([run(flat(150), norms=hump(T=20_000, rising=True, seed=s)) for s in range(2)]
                + [run(flat(-300), env=ACRO, norms=hump(T=20_000, peak=0.5, seed=s)) for s in range(2)])
    rows = scaling_ablation.claims(mirrored, RANDOM)
    shape = [v.outcome for v in rows if v.claim == "4" and "peak lies" not in v.part]
    assert shape == [FAILS, FAILS]
    early = [run(flat(150), norms=hump(T=20_000, peak=0.08, seed=s)) for s in range(2)]  # a peak at 1,600 steps
    assert main(scaling_ablation.claims(early, RANDOM), claim="4")[-1] == FAILS


def test_claim5_reuploading_has_the_largest_variance():
    big, small = hump(seed=1, agents=10) * 3, hump(seed=1, agents=10)
    fams = ("skolik_reuploading", "skolik_baseline")
    for norms, want in (((big, small), HOLDS), ((small, big), FAILS), ((small, small), UNKNOWN)):
        runs = [run(flat(150, agents=10), norms=n, family=f) for n, f in zip(norms, fams)]
        summaries = scaling_ablation._rl.gradient_summaries(runs, "t")
        assert main(scaling_ablation.reuploading_variance(runs, summaries)) == [want]


# --------------------------------------------------------------------------- claim 6 (Fig. 5, 6)


def fig5(aucs, peaks, noise=1.0):
    out = []
    for c, auc, peak in zip([1, 500, 1000, 2500], aucs, peaks):
        loss = np.ones((10, 500))
        loss[:, 200:250] = peak
        norms = hump(T=500, agents=10, seed=c) * peak
        out.append(run(flat(auc, agents=10, noise=noise, seed=c), loss=loss, norms=norms, target_every=c))
    return out


def test_claim6_target_period():
    assert main(target_period.claims(fig5([150, 140, 100, 50], [9, 5, 3, 2]), RANDOM)) == [HOLDS] * 4
    assert main(target_period.claims(fig5([50, 100, 140, 150], [2, 3, 5, 9]), RANDOM)) == [FAILS] * 4
    # Flat: the trends cannot tell (ranks of noise over four C); "equal to or even better" agrees with equal.
    flat_rows = target_period.claims(fig5([150, 149, 151, 150], [5, 5.01, 4.99, 5], noise=40), RANDOM)
    assert main(flat_rows) == [UNKNOWN, HOLDS, UNKNOWN, UNKNOWN]


# --------------------------------------------------------------------------- claim 7 (Fig. 7)


def uqc(value, fam, ent, n=2, env=CART, noise=3.0, seed=0, solved=None):
    return run(flat(value, agents=10, episodes=300, noise=noise, seed=seed), env=env, family=fam, entanglement=ent,
               n_qubits=n, solved=solved)


def fig7(partial_cz, partial_off, full_off, env=CART, noise=3.0):
    return [uqc(partial_cz, "uqc_partial", True, n, env, noise, seed=n) for n in (2, 4)] + \
        [uqc(partial_off, "uqc_partial", False, n, env, noise, seed=10 + n) for n in (2, 4)] + \
        [uqc(full_off, "uqc_full", False, n, env, noise, seed=20 + n) for n in (2, 4)]


def test_claim7_entanglement():
    rows = entanglement.needs_entanglement(fig7(190, 30, 185), CART, RANDOM) + \
        [entanglement.full_without_entanglement(fig7(190, 30, 185), CART, RANDOM)]
    assert main(rows) == [HOLDS, HOLDS]
    mirrored = fig7(190, 185, 30)  # partial learns without CZ, full does not
    rows = entanglement.needs_entanglement(mirrored, CART, RANDOM) + \
        [entanglement.full_without_entanglement(mirrored, CART, RANDOM)]
    assert main(rows) == [FAILS, FAILS]
    line = 22 + V.th().LEARNED_GAP * (195 - 22)
    at_line = fig7(line, line, line, noise=60)
    rows = entanglement.needs_entanglement(at_line, CART, RANDOM) + \
        [entanglement.full_without_entanglement(at_line + [uqc(190, "uqc_full", True)], CART, RANDOM)]
    assert main(rows) == [UNKNOWN, UNKNOWN]


def test_claim7_one_qubit_solves_cartpole_acrobot_needs_more():
    solves = run(flat(195, agents=10, episodes=300), solved=[120] * 10, family="uqc_single", n_qubits=1)
    never = run(flat(30, agents=10, episodes=300), family="uqc_single", n_qubits=1)
    half = run(flat(150, agents=10, episodes=300), solved=[120] * 5 + [-1] * 5, family="uqc_single", n_qubits=1)
    assert [entanglement.single_qubit_solves([r]).outcome for r in (solves, never, half)] == [HOLDS, FAILS, UNKNOWN]

    def acro(single, multi, noise=10.0):
        one = run(flat(single, agents=10, episodes=300, noise=noise), env=ACRO, family="uqc_single", n_qubits=1)
        fams = [("uqc_full", 2), ("uqc_full", 4), ("uqc_partial", 2), ("uqc_partial", 4)]
        return [one] + [uqc(m, f, True, n, ACRO, noise, seed=i) for i, (m, (f, n)) in enumerate(zip(multi, fams))]

    assert entanglement.needs_more_qubits(acro(-480, [-150, -160, -200, -170]), RANDOM).outcome == HOLDS
    assert entanglement.needs_more_qubits(acro(-150, [-480, -470, -460, -475]), RANDOM).outcome == FAILS
    assert entanglement.needs_more_qubits(acro(-400, [-401, -398, -402, -399], 60), RANDOM).outcome == UNKNOWN


# --------------------------------------------------------------------------- claim 8 (Fig. 8)


def test_claim8_global_exponential_local_on_the_border():
    def claim8(local, global_, **kw):
        runs = [bp_run("local", local, **kw), bp_run("global", global_, seed=1, **kw)]
        return [v.outcome for v in barren_plateau.claims(runs)]

    # Global like 2^-n; local between a power law and an exponential: both fits describe it equally well.
    assert claim8(lambda n: n**-1.0 * np.exp(-0.15 * n), lambda n: np.exp(-0.75 * n)) == [HOLDS] * 3
    # A pure power law decays more slowly, yet is not on the border: the polynomial fit is clearly better.
    assert claim8(lambda n: 0.5 * n**-2.0, lambda n: np.exp(-0.75 * n)) == [HOLDS, HOLDS, FAILS]
    # Mirrored: a power-law global cost, and the local one exponential and falling faster.
    assert claim8(lambda n: np.exp(-0.9 * n), lambda n: 0.5 * n**-3.0) == [FAILS, FAILS, FAILS]
    # Flat noise: nothing to fit.
    assert claim8(lambda n: 0.1 + 0 * n, lambda n: 0.1 + 0 * n, agents=200)[1:] == [UNKNOWN] * 2


# --------------------------------------------------------------------------- claim 9 (Fig. 9)


def fig9(norm_of_n, qubits=(2, 4, 6, 8, 10, 12), env=CART, steps=12_000, late=None):
    """Gradient norms per n (10 agents, a spread of 30% of the level); ``late`` scales the variance after 10k."""
    z = np.linspace(-1, 1, 10)[:, None]
    out = []
    for n in qubits:
        level = norm_of_n(n) * np.ones((1, steps))
        spread = 0.3 * level * (np.where(np.arange(steps) >= 10_000, late(n), 1.0) if late else 1.0)
        out.append(run(flat(-200 if env == ACRO else 100, agents=10), env=env, norms=level + spread * z,
                       family="uqc_full", n_qubits=n))
    return out


def test_claim9_similar_range_and_the_late_acrobot_decrease():
    assert main(qubit_scaling.claims(fig9(lambda n: 1.0)), claim="9") == [HOLDS]
    assert main(qubit_scaling.claims(fig9(lambda n: 2.0 ** -n)), claim="9") == [FAILS]  # a barren plateau
    # Flat noise: "a similar range of values" is what flat data show.
    jitter = [1.2, 0.8, 1.1, 0.85, 1.15, 0.9]
    assert main(qubit_scaling.claims(fig9(lambda n: jitter[n // 2 - 1])), claim="9") == [HOLDS]
    wild = [1.5, 0.6, 1.2]  # three n, no trend, too scattered to bound one
    assert main(qubit_scaling.claims(fig9(lambda n: wild[n // 2 - 1], qubits=(2, 4, 6))), claim="9") == [UNKNOWN]
    acro = fig9(lambda n: 1.0, env=ACRO, late=lambda n: 2.0 ** (-n / 4))  # the variance falls with n after 10k
    assert main(qubit_scaling.claims(acro), claim="9", env=ACRO) == [HOLDS, HOLDS]
    rising = fig9(lambda n: 1.0, env=ACRO, late=lambda n: 2.0 ** (n / 4))
    assert main(qubit_scaling.claims(rising), claim="9", env=ACRO) == [HOLDS, FAILS]


def test_claim9_extension_rows_are_marked():
    rows = qubit_scaling.claims(fig9(lambda n: 1.0))
    ext = [v for v in rows if v.extension]
    assert ext and all(v.claim == "4" and "extension" in v.quote for v in ext)
    assert not any(v.extension for v in rows if v.claim == "9")


# --------------------------------------------------------------------------- claim 10 (Fig. 10, 11)


def sv_run(family, informative, val, norm, var, qubits=(2, 4, 6, 8, 10, 12), models=10, epochs=50, noise=0.005,
           data_seed=None):
    cfg = SupervisedConfig(qubits=tuple(qubits), models=models, families=(family,), informative=informative,
                           data_seed=data_seed)
    Q, z = len(qubits), np.linspace(-1, 1, models)
    grid = lambda x: np.broadcast_to(np.asarray(x, dtype=float)[:, None, None], (Q, epochs, models))  # noqa: E731
    acc = grid(val) + noise * z
    norms = grid(norm) * (1 + 0.2 * z)
    metrics = {"qubits": np.array(qubits), f"{family}.val_acc": acc, f"{family}.train_acc": acc + 0.01,
               f"{family}.mse": 0.5 - acc / 2, f"{family}.val_mse": 0.5 - acc / 2,
               f"{family}.grad_norm": norms.copy(),
               f"{family}.grad_norm_var": np.broadcast_to(np.asarray(var, float)[:, None], (Q, epochs)).copy()}
    return SimpleNamespace(config=cfg, metrics=metrics, key=fake_key())


N = np.array([2, 4, 6, 8, 10, 12.0])
FIG10 = dict(sk_val=[0.85, 0.8, 0.75, 0.72, 0.7, 0.66], uq_val=[0.9, 0.91, 0.92, 0.92, 0.93, 0.93],
             sk_norm=0.5 * 2 ** (-N / 2), sk_var=0.1 * 2.0 ** -N,
             uq_norm=[0.2, 0.25, 0.18, 0.22, 0.19, 0.24], uq_var=[0.01, 0.012, 0.009, 0.011, 0.013, 0.01])


def fig10(**kw):
    d = {**FIG10, **kw}
    return [sv_run("skolik_reuploading", "two", d["sk_val"], d["sk_norm"], d["sk_var"]),
            sv_run("uqc_full", "two", d["uq_val"], d["uq_norm"], d["uq_var"])]


def rows10(runs):
    return [v.outcome for v in supervised.claims(runs) if "informative=two" in v.env]


def test_claim10_supervised():
    # accuracy above, Skolik below 70% at 12, Skolik gradients fall, UQC no trend, cost below, UQC no drop
    assert rows10(fig10()) == [HOLDS] * 6
    mirrored = dict(sk_val=FIG10["uq_val"][::-1], uq_val=FIG10["sk_val"], sk_norm=2 ** (N / 4) * 0.1,
                    sk_var=0.01 * 2.0 ** (N / 2), uq_norm=0.5 * 2 ** -N, uq_var=0.1 * 4.0 ** -N)  # UQC: twice the
    # barren-plateau rate, a clear trend beyond claim 10's equivalence margin
    assert rows10(fig10(**mirrored)) == [FAILS] * 6
    flat_ = dict(sk_val=[0.7] * 6, uq_val=[0.7] * 6)
    runs = [sv_run("skolik_reuploading", "two", flat_["sk_val"], [0.2] * 6, [0.01] * 6, noise=0.2),
            sv_run("uqc_full", "two", flat_["uq_val"], [0.2] * 6, [0.01] * 6, noise=0.2)]
    out = rows10(runs)
    # Flat noise: accuracy, the 70% line, Skolik's trend and the cost cannot tell; "no clear trend" and
    # "does not decrease" agree with flat data.
    assert [out[i] for i in (0, 1, 2, 4)] == [UNKNOWN] * 4 and [out[i] for i in (3, 5)] == [HOLDS, HOLDS]


def test_claim10_uqc_trend_read_at_every_epoch():
    """A UQC variance that falls with n at epoch 1 only: the verdict depends on the epoch, not enough data."""
    runs = fig10()
    var = runs[1].metrics["uqc_full.grad_norm_var"]
    var[:, 0] = 0.1 * 2.0 ** -N
    assert rows10(runs)[3] == UNKNOWN


# --------------------------------------------------------------------------- sensitivity and power


def test_every_row_has_sensitivity_and_comparisons_have_power():
    rows = scaling_ablation.claims(fig3(CART, *CART_PAPER) + fig3(ACRO, *ACRO_PAPER), RANDOM)
    for v in rows:
        if "left_out" in v.details or v.claim == "4":
            continue
        assert v.sensitivity and v.power and "z" in v.power, v
        for name, s in v.sensitivity.items():
            lo, hi = V.RANGES[name][:2]
            assert s["range"] == [lo, hi] and lo <= s["stands"][0] <= s["stands"][1] <= hi


def test_sensitivity_finds_the_learned_line_flip():
    """A full-encoding run at 30% of the gap: fails at LEARNED_GAP 0.5, holds below 0.3 (flip inside the range)."""
    final = 22 + 0.3 * (195 - 22)
    runs = [uqc(final, "uqc_full", False, n=2, noise=1), uqc(190, "uqc_full", False, n=4, seed=1)]
    v = V.with_sensitivity(lambda: [entanglement.full_without_entanglement(runs, CART, RANDOM)])[0]
    assert v.outcome == FAILS and v.sensitive
    flip = v.sensitivity["LEARNED_GAP"]["flips"][0]
    assert flip["side"] == "<=" and flip["to"] in (HOLDS, UNKNOWN) and 0.27 < flip["at"] < 0.31
    assert f"flips at LEARNED_GAP <= {flip['at']:.3g}" in v.verdict_text() and "**sensitive**" in v.verdict_text()


@pytest.mark.parametrize("z, need", [(1.32, 46), (0.27, 1077), (0.67, 175)])
def test_power_agents_per_arm(z, need):
    """Agents per arm for 80% power at 5% from a row's effect and SE at 10 agents per arm."""
    p = V.power(z, 1.0, 10)
    assert p["n_for_power"] == pytest.approx(need, rel=0.02) and p["decided"] is False
    assert V.power(3.0, 1.0, 10)["decided"] is True
    assert V.rank_power(0.5, 6)["more_agents_help"] is False


def test_claim10_second_series_without_the_output_weight():
    """Runs that record grad_norm_body get its trend beside the verdict's; older runs say it is missing."""
    runs = fig10()
    assert "not recorded" in supervised.claims(runs)[2].details["without_w_out"]
    for r in runs:
        f = r.config.families[0]
        r.metrics[f + ".grad_norm_body"] = r.metrics[f + ".grad_norm"][::-1].copy()  # rising with n
        r.metrics[f + ".grad_norm_body_var"] = r.metrics[f + ".grad_norm_var"][::-1].copy()
    v = supervised.claims(runs)[2]
    assert v.outcome == HOLDS and v.details["rho_norm_without_w_out epoch 1"] == pytest.approx(1.0)


def test_claim10_reads_the_datasets_variance():
    """One dataset where UQC trails Skolik at n = 2 beyond the models' noise is a finding on that dataset only;
    over datasets (paired by data seed, SE sd / sqrt(D)) a dataset that goes the other way leaves it open."""
    sk = [0.85, 0.8, 0.75, 0.72, 0.7, 0.66]
    uq0 = [0.83] + [a + 0.05 for a in sk[1:]]  # UQC behind at n = 2 on dataset 0
    uq1 = [0.88] + [a + 0.05 for a in sk[1:]]  # ahead on dataset 1
    norms = dict(norm=FIG10["uq_norm"], var=FIG10["uq_var"])
    one = [sv_run("skolik_reuploading", "two", sk, **norms), sv_run("uqc_full", "two", uq0, **norms)]
    assert rows10(one)[0] == FAILS
    two = one + [sv_run("skolik_reuploading", "two", sk, data_seed=1, **norms),
                 sv_run("uqc_full", "two", uq1, data_seed=1, **norms)]
    row = [v for v in supervised.claims(two) if "informative=two" in v.env][0]
    assert row.outcome == UNKNOWN and "over 2 datasets" in row.headline and row.details["datasets"] == 2
