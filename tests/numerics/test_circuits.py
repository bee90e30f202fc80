"""The circuit-family registry (docs/study.md#s1): fast paths against the reference engine, a toy family."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from test_models import input_dim, random_params

from study.base.config import from_dict
from study.numerics import circuits, envs
from study.numerics.circuits import CircuitFamily
from study.numerics.models import build_model
from study.numerics.optim import StackedAMSGrad
from study.numerics.simulator import Rotation
from study.trainers.dqn import DQNRunConfig, train

FAST = [name for name in circuits.names() if circuits.has_fast_path(circuits.get(name))]
FAST_CASES = [
    (f, n, L, e)
    for f in FAST
    for n, L, e in [(1, 1, True), (1, 4, False), (2, 1, True), (3, 3, False), (4, 2, True), (5, 3, True), (7, 2, False)]
    if input_dim(f, n) is not None
]


def test_every_paper_family_has_a_fast_path():
    assert set(FAST) == set(circuits.names())


@pytest.mark.parametrize("family,n,L,ent", FAST_CASES, ids=[f"{f}-n{n}-L{L}-{e}" for f, n, L, e in FAST_CASES])
def test_fast_path_equals_reference_engine(family, n, L, ent):
    """A family's own state method equals its gate list evolved by the simulator: states and gradients, complex128."""
    cfg = dict(family=family, n_qubits=n, n_layers=L, input_dim=input_dim(family, n), observables=["Z0"],
               entanglement=ent, precision="complex128")
    model = build_model(cfg)
    fam = model.family
    gen = torch.Generator().manual_seed(10 * n + L)
    params = {k: v.requires_grad_(True) for k, v in random_params(model, 2, gen, torch.float64).items() if k != "w_out"}
    x = torch.randn((2, 3, model.config.input_dim), generator=gen, dtype=torch.float64)
    fast, ref = fam.state(params, x), CircuitFamily.state(fam, params, x)
    assert fast.shape == ref.shape == (2, 3, 2**n)
    torch.testing.assert_close(fast, ref, atol=1e-12, rtol=0)
    w = torch.randn(fast.shape, generator=gen, dtype=torch.complex128)
    g_fast = torch.autograd.grad((fast * w).real.sum(), list(params.values()))
    g_ref = torch.autograd.grad((ref * w).real.sum(), list(params.values()))
    for name, a, b in zip(params, g_fast, g_ref, strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0, msg=lambda m, name=name: f"grad {name}: {m}")


def test_half_z_observables():
    assert circuits.half_z_observables(2) == ("Z0", "Z1")
    assert circuits.half_z_observables(6) == ("Z0Z1Z2", "Z3Z4Z5")


def test_environment_features_know_no_family():
    cart = np.array([0.5, -2.0, 0.1, 3.0])
    np.testing.assert_array_equal(envs.features("CartPole-v0", cart), cart)
    for name in circuits.names():  # the family's transform comes on top of the environment's features
        expected = circuits.get(name).observe(cart, envs.env_spec("CartPole-v0"))
        np.testing.assert_array_equal(envs.preprocess("CartPole-v0", cart, name), expected)


# --------------------------------------------------------------------------- a new family: one class, one line


class ToyProduct(CircuitFamily):
    """RX(lam_q s_q) then RY(theta_q) on every qubit, no entanglement: <Z_q> = cos(lam_q s_q) cos(theta_q)."""

    name = "toy_product"
    groups = {"variational": ("theta",), "input_scaling": ("lam",)}

    def shapes(self):
        return {"theta": (self.n,), "lam": (self.n,)}  # one feature per qubit: d = n

    def init(self, g):
        theta = torch.rand(self.n, generator=g, dtype=self.dtype) * math.pi
        return {"theta": theta, "lam": torch.ones(self.n, dtype=self.dtype)}

    def gates(self, params, x):
        return [Rotation("x", params["lam"][:, None] * x), Rotation("y", params["theta"][:, None])]


@pytest.fixture
def toy(monkeypatch):
    monkeypatch.setitem(circuits.REGISTRY, ToyProduct.name, ToyProduct)  # the one registry line
    return dict(family=ToyProduct.name, n_qubits=3, n_layers=1, input_dim=3, observables=["Z0", "Z1", "Z2"],
                rescaling="expectation")


def test_toy_family_evaluates_and_trains_through_model(toy):
    model = build_model(toy)
    params = model.init_params([0, 1])
    assert model.groups()["input_scaling"] == ("lam",) and params["w_out"].shape == (2, 3)
    x = torch.rand((2, 5, 3), generator=torch.Generator().manual_seed(0))
    expected = torch.cos(params["lam"][:, None] * x) * torch.cos(params["theta"][:, None])
    torch.testing.assert_close(model(params, x), expected, atol=1e-6, rtol=0)
    target = torch.full((2, 5, 3), 0.3)
    loss = lambda p: ((model(p, x) - target) ** 2).mean(dim=(1, 2))  # noqa: E731
    opt = StackedAMSGrad(params, {"theta": 0.05, "lam": 0.05, "w_out": 0.05})
    first = loss(params)
    for _ in range(40):
        leaves = {k: v.detach().requires_grad_(True) for k, v in params.items()}
        grads = dict(zip(leaves, torch.autograd.grad(loss(leaves).sum(), list(leaves.values())), strict=True))
        opt.step(params, grads, torch.ones(2, dtype=torch.bool))
    assert torch.all(loss(params) < 0.5 * first)


def test_toy_family_runs_dqn(toy):
    cfg = from_dict(DQNRunConfig, {"env": "CartPole-v0", "agents": 2, "seed": 1, "dqn": {"episodes": 2},
                                   "model": {**toy, "n_qubits": 4, "input_dim": 4, "observables": ["Z0Z1", "Z2Z3"]}})
    m = train(cfg)
    assert m["returns"].shape == (2, 2) and np.isfinite(np.nanmax(m["loss"]))


@pytest.mark.parametrize("family,n", [("uqc_full", 2), ("uqc_full", 4), ("uqc_partial", 4)])
def test_per_agent_entanglement_equals_each_agent_alone(family, n):
    from study.numerics.models import Model, ModelConfig

    torch.manual_seed(0)
    cfg = ModelConfig(family=family, n_qubits=n, n_layers=3, input_dim=4, observables=("Z0",),
                      precision="complex128")
    mixed = Model(cfg, entangled=[True, False, True])
    params = mixed.init_params([1, 2, 3])
    params = {k: v + 0.3 * torch.rand_like(v) for k, v in params.items()}  # w away from 0: the ring matters
    x = torch.randn(3, 5, 4, dtype=torch.float64)
    got = mixed.state(params, x)
    for a, ring in enumerate([True, False, True]):
        alone = Model(dataclasses.replace(cfg, entanglement=ring))
        want = alone.state({k: v[a : a + 1] for k, v in params.items()}, x[a : a + 1])
        torch.testing.assert_close(got[a : a + 1], want, rtol=0, atol=1e-13)
    sub = mixed.rows(np.array([1, 2]))
    torch.testing.assert_close(sub.state({k: v[1:] for k, v in params.items()}, x[1:]), got[1:], rtol=0, atol=1e-13)
    # the ring changes the state, so the mask is not silently ignored
    assert not torch.allclose(got[1], Model(cfg).state({k: v[1:2] for k, v in params.items()}, x[1:2])[0])


def test_per_agent_entanglement_is_refused_where_the_fast_path_cannot_switch_it():
    from study.numerics.models import Model, ModelConfig

    with pytest.raises(ValueError, match="entanglement per agent"):
        Model(ModelConfig(family="skolik_baseline"), entangled=[True, False])
    with pytest.raises(ValueError, match="entanglement per agent"):
        Model(ModelConfig(family="uqc_full", n_qubits=6, observables=("Z0",)), entangled=[True, False])
    with pytest.raises(ValueError, match="needs config.entanglement"):
        Model(ModelConfig(family="uqc_full", n_qubits=2, observables=("Z0",), entanglement=False), entangled=[True])
    two = Model(ModelConfig(family="uqc_full", n_qubits=2, observables=("Z0",)), entangled=[True, False])
    with pytest.raises(ValueError, match="mask for 2 agents, inputs for 3"):
        two.state(Model(two.config).init_params([0, 1, 2]), torch.zeros(3, 1, 4))
