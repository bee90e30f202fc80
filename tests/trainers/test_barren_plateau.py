"""Barren-plateau study (docs/study.md#s6): first-step gradients, fits, claim 8, and Cerezo et al.'s closed forms."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from study import pennylane_ref as oracle
from study.base.config import ConfigError, from_dict
from study.numerics.envs import make_env
from study.numerics.models import Model
from study.numerics.simulator import Observables, Rotation, evolve
from study.trainers import barren_plateau as bp


def small(**kw) -> bp.BarrenPlateauConfig:
    base = dict(qubits=(2, 4), agents=6, chunk=4, precision="complex128")
    return bp.BarrenPlateauConfig(**{**base, **kw})


# --------------------------------------------------------------------------- config


def test_config_defaults_match_spec():
    c = bp.BarrenPlateauConfig()
    assert c.qubits == (2, 4, 6, 8, 10, 12, 14, 16)
    assert (c.n_layers, c.agents, c.batch_size, c.gamma, c.cost) == (5, 1000, 16, 0.99, "local")


@pytest.mark.parametrize(
    "data, key",
    [
        ({"agentz": 3}, "agentz"),
        ({"qubits": [2, 3]}, "qubits"),
        ({"qubits": [2, 2]}, "qubits"),
        ({"cost": "medium"}, "cost"),
        ({"agents": 1}, "agents"),
        ({"chunk": 0}, "chunk"),
        ({"gamma": 1.5}, "gamma"),
    ],
)
def test_config_rejects_bad_input_naming_the_key(data, key):
    with pytest.raises(ConfigError, match=key):
        from_dict(bp.BarrenPlateauConfig, data)


def test_observables_of_both_costs():
    assert bp.observables(2, "local") == ("Z0", "Z1")
    assert bp.observables(4, "local") == ("Z0Z1", "Z2Z3")
    assert bp.observables(4, "global") == ("Z0Z1Z2Z3", "X0X1X2X3")
    m = bp.model_config(small(), 6)
    got = (m.family, m.init, m.rescaling, m.output_scaling, m.input_dim)
    assert got == ("uqc_full", "uniform_2pi", "skolik", False, 4)


# --------------------------------------------------------------------------- first step


def test_each_agent_takes_one_random_step_of_its_own_seeded_cartpole():
    tr = bp.first_transitions(seed=3, agents=60)
    assert tr["s"].shape == (60, 4) and tr["s2"].shape == (60, 4)
    assert np.all(tr["r"] == 1.0) and np.all(tr["done"] == 0.0)
    assert set(np.unique(tr["a"])) == {0, 1}  # epsilon = 1: both actions occur
    assert len(np.unique(tr["s"][:, 0])) == 60  # every agent resets its own environment
    env = make_env("CartPole-v0")
    obs, _ = env.reset(seed=bp.derive_seed(3, 0, 7))
    np.testing.assert_allclose(tr["s"][7], obs)  # UQC sees the raw observation (docs/study.md#s3)
    obs2, *_ = env.step(int(tr["a"][7]))
    np.testing.assert_allclose(tr["s2"][7], obs2)
    assert not np.allclose(bp.first_transitions(seed=4, agents=60)["s"], tr["s"])


def test_unique_transition_gives_the_gradient_of_the_full_batch_of_copies():
    cfg = small(qubits=(4,))
    model = Model(bp.model_config(cfg, 4))
    params = model.init_params(bp.param_seeds(cfg.seed, 4, cfg.agents))
    tr = bp.first_transitions(cfg.seed, cfg.agents)
    rows = slice(0, cfg.agents)
    l1, g1 = bp.first_step_gradients(model, params, bp.replay_batch(tr, rows, 1, model.dtype, "cpu"), cfg.gamma)
    l16, g16 = bp.first_step_gradients(model, params, bp.replay_batch(tr, rows, 16, model.dtype, "cpu"), cfg.gamma)
    torch.testing.assert_close(l1, l16, rtol=1e-12, atol=1e-12)
    for k in g1:
        torch.testing.assert_close(g1[k], g16[k], rtol=1e-10, atol=1e-12)
    full = bp.execute(small(dedupe=False))
    dedup = bp.execute(small(dedupe=True))
    np.testing.assert_allclose(dedup["grad_norm"], full["grad_norm"], rtol=1e-10)


def test_gradient_norm_matches_pennylane_oracle():
    """One agent's first-step gradient, rebuilt with PennyLane: loss, target = online, all parameters."""
    cfg = small(qubits=(4,), agents=2, cost="global")
    metrics = bp.execute(cfg)
    mc = bp.model_config(cfg, 4)
    model = Model(mc)
    params = model.init_params(bp.param_seeds(cfg.seed, 4, cfg.agents))
    tr = bp.first_transitions(cfg.seed, cfg.agents)
    for k in range(cfg.agents):
        leaves = {name: t.clone().requires_grad_(True) for name, t in params.items()}
        s, s2 = (torch.as_tensor(tr[key][k], dtype=torch.float64) for key in ("s", "s2"))
        with torch.no_grad():
            y = tr["r"][k] + cfg.gamma * oracle.q_values(mc, params, k, s2).max() * (1 - tr["done"][k])
        q = oracle.q_values(mc, leaves, k, s)[int(tr["a"][k])]
        loss = (y - q) ** 2
        loss.backward()
        norm = math.sqrt(sum(float(t.grad[k].pow(2).sum()) for t in leaves.values()))
        assert metrics["grad_norm"][0, k] == pytest.approx(norm, rel=1e-8)
        assert metrics["loss"][0, k] == pytest.approx(float(loss.detach()), rel=1e-8)


def test_execute_shapes_progress_determinism_and_chunk_invariance():
    calls = []
    cfg = small(agents=7, chunk=3)
    m = bp.execute(cfg, progress=lambda done, total, **kw: calls.append((done, total, kw)))
    assert list(m["qubits"]) == [2, 4]
    for key in ("grad_norm", "loss", "grad_norm_variational", "grad_norm_input_scaling", "grad_norm_output_scaling"):
        assert m[key].shape == (2, 7) and np.all(np.isfinite(m[key]))
    assert calls[-1][:2] == (6, 6) and [c[0] for c in calls] == list(range(1, 7)) and calls[0][2] == {"n": 2}
    again = bp.execute(cfg)
    np.testing.assert_array_equal(again["grad_norm"], m["grad_norm"])
    other_chunk = bp.execute(small(agents=7, chunk=7))
    np.testing.assert_allclose(other_chunk["grad_norm"], m["grad_norm"], rtol=1e-10)
    other_seed = bp.execute(small(agents=7, seed=1))
    assert not np.allclose(other_seed["grad_norm"], m["grad_norm"])
    # Norm over all parameters = root of the sum of the group norms squared (docs/study.md#s4).
    groups = sum(m[f"grad_norm_{g}"] ** 2 for g in ("variational", "input_scaling", "output_scaling"))
    np.testing.assert_allclose(np.sqrt(groups), m["grad_norm"], rtol=1e-12)


def test_work_and_estimate():
    cfg = bp.BarrenPlateauConfig(agents=10, qubits=(2, 4, 6), chunk=4)
    assert bp.work(cfg) == {"runs": 1, "agents": 10, "qubits": [2, 4, 6], "circuits": 3 * 10 * 2}
    assert bp.work(bp.BarrenPlateauConfig(agents=10, qubits=(2,), dedupe=False))["circuits"] == 10 * 16 * 2
    est = bp.estimate_seconds(cfg)
    assert 0 < est < 60
    assert bp.estimate_seconds(bp.BarrenPlateauConfig(agents=10, qubits=(2, 4, 6, 16), chunk=4)) > est


# --------------------------------------------------------------------------- fits (claim 8: test_verdict.py)


def test_fits_recover_exact_laws():
    n = np.array([2, 4, 6, 8, 10])
    e = bp.fit_exponential(n, 3.0 * np.exp(-0.5 * n))
    assert e.slope == pytest.approx(-0.5) and e.intercept == pytest.approx(math.log(3)) and e.r2 == pytest.approx(1)
    p = bp.fit_polynomial(n, 2.0 * n**-3.0)
    assert p.slope == pytest.approx(-3.0) and p.intercept == pytest.approx(math.log(2)) and p.r2 == pytest.approx(1)
    assert bp.fit_exponential(n, 2.0 * n**-3.0).r2 < 0.99  # a power law is not a straight line in n


# --------------------------------------------------------------------------- Cerezo et al. closed forms

SAMPLES = 100_000


def product_rx_gradients(n: int, cost: str, samples: int = SAMPLES, seed: int = 0) -> np.ndarray:
    """dC/dtheta_0 for the product circuit RX(theta_j) on each qubit, theta ~ U[0, 2 pi], by autograd."""
    if cost == "global":
        # |0..0><0..0| = prod_j (1 + Z_j) / 2 = 2^-n sum over subsets S of Z_S (empty S: identity).
        subsets = [c for r in range(1, n + 1) for c in itertools.combinations(range(n), r)]
        obs = Observables(["".join(f"Z{q}" for q in c) for c in subsets], n)
    else:
        obs = Observables([f"Z{q}" for q in range(n)], n)
    g = torch.Generator().manual_seed(1000 * n + seed)
    out = []
    for start in range(0, samples, 25_000):
        theta = (torch.rand((min(25_000, samples - start), n), generator=g, dtype=torch.float64) * 2 * math.pi)
        theta.requires_grad_(True)
        e = obs.expectations(evolve(n, [Rotation("x", theta)], torch.complex128))
        if cost == "global":
            cost_value = 1 - (1 + e.sum(-1)) / 2**n  # C_G = 1 - prod_j cos^2(theta_j / 2)
        else:
            cost_value = 1 - ((1 + e) / 2).mean(-1)  # C_L = 1 - (1/n) sum_j cos^2(theta_j / 2)
        (grad,) = torch.autograd.grad(cost_value.sum(), theta)
        out.append(grad[:, 0].numpy())
    return np.concatenate(out)


def test_product_circuit_costs_are_what_the_closed_forms_assume():
    theta = torch.tensor([[0.3, 1.1, 2.0]], dtype=torch.float64)
    c2 = torch.cos(theta / 2) ** 2
    subsets = [c for r in range(1, 4) for c in itertools.combinations(range(3), r)]
    e = Observables(["".join(f"Z{q}" for q in c) for c in subsets], 3).expectations(
        evolve(3, [Rotation("x", theta)], torch.complex128))
    torch.testing.assert_close(1 - (1 + e.sum(-1)) / 8, 1 - c2.prod(-1))


@pytest.mark.parametrize("n", range(2, 9))
def test_cerezo_variances_reproduced(n):
    """Var[dC_G/dtheta] = (1/8)(3/8)^(n-1) and Var[dC_L/dtheta] = 1/(8 n^2) within 4 standard errors.

    The sample variance of N draws has relative standard error sqrt(2/(N-1) + (kappa-3)/N) with
    kappa = E[g^4]/E[g^2]^2. With g_G = (sin theta_0 / 2) prod_{j>0} cos^2(theta_j/2):
    E[sin^4]/E[sin^2]^2 = 3/2 and E[cos^8(t/2)]/E[cos^4(t/2)]^2 = (35/128)/(3/8)^2 = 35/18, so
    kappa_G = 1.5 (35/18)^(n-1) (relative s.e. 4.0 % at n = 8, N = 1e5); g_L = sin theta_0 / (2n)
    has kappa_L = 1.5 (0.2 %).
    """
    for cost, theory, kappa in (
        ("global", (1 / 8) * (3 / 8) ** (n - 1), 1.5 * (35 / 18) ** (n - 1)),
        ("local", 1 / (8 * n**2), 1.5),
    ):
        var = float(bp.gradient_variance(product_rx_gradients(n, cost)))
        rel_se = math.sqrt(2 / (SAMPLES - 1) + (kappa - 3) / SAMPLES)
        assert abs(var / theory - 1) < 4 * rel_se, (cost, var, theory, rel_se)
