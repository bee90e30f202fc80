"""Claim checks (SPEC S9) on synthetic runs where the right verdict is known."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from study import claims
from study.claims import FAILS, HOLDS, UNKNOWN
from study.config import from_dict
from study.dqn import DQNRunConfig

RANDOM = {"CartPole-v0": 22.0, "Acrobot-v1": -490.0}


def observables(env, n):
    """Valid observables for an n-qubit model on env (one per action)."""
    if env == "CartPole-v0":
        half = n // 2
        return ["Z0", "X0"] if n == 1 else ["".join(f"Z{q}" for q in range(half)), "".join(f"Z{q}" for q in range(half, n))]
    return {1: ["Z0", "Y0", "X0"], 2: ["Z0", "Z0Z1", "Z1"]}.get(n, ["Z0", "Z1", "Z2"])


def run(returns, env="CartPole-v0", norms=None, solved=None, loss=None, **model):
    obs = observables(env, model.get("n_qubits", 4))
    cfg = from_dict(DQNRunConfig, {"env": env, "model": {"observables": obs, **model}})
    returns = np.asarray(returns, dtype=float)
    A = returns.shape[0]
    if norms is None:
        norms = np.ones((A, 10))
    metrics = {
        "returns": returns,
        "solved_episode": np.full(A, -1) if solved is None else np.asarray(solved),
        "grad_norm_total": norms,
        "loss": np.ones((A, 10)) if loss is None else loss,
    }
    return SimpleNamespace(config=cfg, metrics=metrics)


def flat(value, agents=3, episodes=50):
    return np.full((agents, episodes), float(value))


def test_no_output_scaling_claim_both_ways():
    bad = [run(flat(20), output_scaling=False), run(flat(25), family="skolik_baseline", output_scaling=False)]
    assert claims.claim_no_output_scaling(bad, RANDOM).outcome == HOLDS
    good = bad + [run(flat(150), input_scaling=False, output_scaling=False)]
    assert claims.claim_no_output_scaling(good, RANDOM).outcome == FAILS
    assert claims.claim_no_output_scaling([run(flat(20, episodes=5), output_scaling=False)], RANDOM).outcome == UNKNOWN
    assert claims.claim_no_output_scaling([run(flat(20))], RANDOM).outcome == UNKNOWN


def test_input_scaling_and_reuploading_claims():
    runs = [
        run(flat(150), family="skolik_reuploading", input_scaling=True),
        run(flat(100), family="skolik_reuploading", input_scaling=False),
        run(flat(60), family="skolik_baseline", input_scaling=True),
        run(flat(40), family="skolik_baseline", input_scaling=False),
    ]
    assert claims.claim_input_scaling(runs, RANDOM).outcome == HOLDS
    assert claims.claim_reuploading(runs, RANDOM).outcome == HOLDS
    swapped = [runs[0], run(flat(200), family="skolik_reuploading", input_scaling=False), runs[2], runs[3]]
    assert claims.claim_input_scaling(swapped, RANDOM).outcome == FAILS
    worse = [run(flat(10), family="skolik_reuploading", input_scaling=True),
             run(flat(10), family="skolik_reuploading", input_scaling=False), runs[2], runs[3]]
    assert claims.claim_reuploading(worse, RANDOM).outcome == FAILS
    assert claims.claim_reuploading(runs[:2], RANDOM).outcome == UNKNOWN
    # Pairs where neither run beats random play are uninformative.
    flat_pairs = [run(flat(20), family="skolik_reuploading", input_scaling=True),
                  run(flat(25), family="skolik_reuploading", input_scaling=False)]
    assert claims.claim_input_scaling(flat_pairs, RANDOM).outcome == UNKNOWN


def hump(T=2000, agents=4, rising=False, seed=0):
    t = np.linspace(0, 1, T)
    base = t if rising else np.exp(-((t - 0.3) ** 2) / 0.02)
    rng = np.random.default_rng(seed)
    scale = 1 + rng.random((agents, 1)) * 2
    return 0.1 + base[None] * scale


def test_gradient_trend_claim():
    ok = [run(flat(100), norms=hump()), run(flat(-300, episodes=50), env="Acrobot-v1", norms=hump(rising=True))]
    assert claims.claim_gradient_trend(ok).outcome == HOLDS
    wrong = [run(flat(100), norms=hump(rising=True)), run(flat(-300), env="Acrobot-v1", norms=hump())]
    assert claims.claim_gradient_trend(wrong).outcome == FAILS
    short = [run(flat(100), norms=hump(T=50))]
    assert claims.claim_gradient_trend(short).outcome == UNKNOWN


def test_reuploading_variance_claim():
    big, small = hump(seed=1) * 3, hump(seed=1)
    runs = [run(flat(1), norms=big, family="skolik_reuploading"), run(flat(1), norms=small, family="skolik_baseline")]
    assert claims.claim_reuploading_variance(runs).outcome == HOLDS
    runs = [run(flat(1), norms=small, family="skolik_reuploading"), run(flat(1), norms=big, family="skolik_baseline")]
    assert claims.claim_reuploading_variance(runs).outcome == FAILS


def target_runs(aucs, loss_peaks, env="CartPole-v0"):
    out = []
    for c, auc, peak in zip([1, 500, 1000, 2500], aucs, loss_peaks):
        r = run(flat(auc), env=env)
        r.config = from_dict(DQNRunConfig, {**_plain(r.config), "dqn": {"target_every": c}})
        loss = np.ones((3, 500))
        loss[:, 200:250] = peak
        r.metrics["loss"] = loss
        out.append(r)
    return out


def _plain(cfg):
    from study.config import to_dict

    d = to_dict(cfg)
    d.pop("dqn")
    return d


def test_target_period_claims():
    v = claims.claims_target_period(target_runs([150, 140, 100, 50], [9, 5, 3, 2]), RANDOM)
    assert [x.outcome for x in v] == [HOLDS, HOLDS, HOLDS]
    v = claims.claims_target_period(target_runs([50, 100, 140, 150], [2, 3, 5, 9]), RANDOM)
    assert [x.outcome for x in v] == [FAILS, FAILS, FAILS]
    assert all(x.outcome == UNKNOWN for x in claims.claims_target_period(target_runs([1, 2], [1, 2]), RANDOM))
    # No C beat random play: the return claims cannot tell, the loss claim still can.
    v = claims.claims_target_period(target_runs([20, 21, 22, 23], [9, 5, 3, 2]), RANDOM)
    assert [x.outcome for x in v] == [UNKNOWN, UNKNOWN, HOLDS]


def test_entanglement_claims():
    def uqc(value, fam, ent, n=2, env="CartPole-v0", solved=None):
        return run(np.full((3, 300), float(value)), env=env, solved=solved, family=fam, entanglement=ent, n_qubits=n)

    runs = [
        uqc(180, "uqc_partial", True), uqc(30, "uqc_partial", False),
        uqc(190, "uqc_full", True), uqc(170, "uqc_full", False),
        run(np.full((3, 300), 195.0), solved=[110, 105, 119], family="uqc_single", n_qubits=1),
        run(np.full((3, 300), -480.0), env="Acrobot-v1", family="uqc_single", n_qubits=1),
        uqc(-150, "uqc_full", True, env="Acrobot-v1"),
    ]
    v = claims.claims_entanglement(runs, RANDOM)
    assert [x.outcome for x in v] == [HOLDS, HOLDS, HOLDS, HOLDS]
    runs[1] = uqc(185, "uqc_partial", False)
    runs[3] = uqc(25, "uqc_full", False)
    runs[4] = run(np.full((3, 300), 30.0), family="uqc_single", n_qubits=1)
    runs[5] = run(np.full((3, 300), -100.0), env="Acrobot-v1", solved=[110, 101, 100], family="uqc_single", n_qubits=1)
    v = claims.claims_entanglement(runs, RANDOM)
    assert [x.outcome for x in v] == [FAILS, FAILS, FAILS, FAILS]
    # Too short to tell: a 150-episode single-qubit run, and Acrobot where no multi-qubit UQC learned.
    runs[4] = run(np.full((3, 150), 30.0), family="uqc_single", n_qubits=1)
    runs[6] = uqc(-495, "uqc_full", True, env="Acrobot-v1")
    v = claims.claims_entanglement(runs, RANDOM)
    assert [x.outcome for x in v][2:] == [UNKNOWN, UNKNOWN]


def test_qubit_scaling_claim():
    def at(n, scale):
        return run(flat(100), norms=hump() * scale, family="uqc_full", n_qubits=n)

    assert claims.claim_qubit_scaling([at(2, 1), at(4, 1.5), at(6, 0.8)]).outcome == HOLDS
    assert claims.claim_qubit_scaling([at(2, 1), at(4, 0.1), at(6, 0.001)]).outcome == FAILS
    assert claims.claim_qubit_scaling([at(2, 1), at(4, 1)]).outcome == UNKNOWN


def test_random_policy_return_is_that_of_random_play():
    cart = claims.random_policy_return("CartPole-v0", episodes=30)
    assert 10 < cart < 40  # random CartPole episodes last about 22 steps


def test_verdict_table_has_three_columns():
    pd = pytest.importorskip("pandas")
    table = claims.verdict_table([claims.Verdict("c", HOLDS, "x")])
    assert isinstance(table, pd.DataFrame) and list(table.columns) == ["claim", "numbers", "verdict"]
