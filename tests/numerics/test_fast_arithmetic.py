"""The opt-in fast arithmetic (``arithmetic: fast``, docs/performance.md#the-fast-arithmetic): its tolerance against
exact and complex128, its config field, its layout invariance, and that exact (the default) is untouched."""
from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from same_metrics import assert_same

from study import verify
from study.base.config import ConfigError, from_dict, to_dict
from study.numerics import circuits
from study.numerics.circuits import fast
from study.numerics.gradients import td_loss
from study.numerics.models import Model, ModelConfig
from study.records.checkpoint import Checkpoint
from study.records.digest import match_key, reference_digests
from study.trainers import packing
from study.trainers.barren_plateau import BarrenPlateauConfig
from study.trainers.dqn import DQNRunConfig, train
from study.trainers.supervised import SupervisedConfig
from study.validate import fig3_config

# Loss and gradients (of order 1) of fast in float32 lie within FLOAT32 of complex128, as exact's do (both
# about 1e-7 to 7e-7 here); fast in complex128 within FLOAT64 of exact in complex128.
FLOAT32, FLOAT64 = 2e-6, 1e-12


def _observables(n: int) -> tuple[str, ...]:
    if n == 1:
        return ("Z0", "X0")  # a non-diagonal one too: read from the complex state
    h = n // 2
    return "".join(f"Z{q}" for q in range(h)), "".join(f"Z{q}" for q in range(h, n))


CASES = [("skolik_baseline", 4, 4, True), ("skolik_baseline", 3, 3, False), ("skolik_reuploading", 4, 4, True),
         ("skolik_reuploading", 2, 2, False), ("skolik_reuploading", 6, 6, True), ("skolik_baseline", 5, 5, True),
         ("uqc_single", 1, 4, True), ("uqc_full", 2, 4, True), ("uqc_full", 4, 4, True), ("uqc_full", 3, 4, False),
         ("uqc_partial", 4, 8, True), ("uqc_partial", 2, 6, False), ("uqc_full", 6, 4, True),
         ("uqc_full", 8, 4, False)]


def _loss_and_grads(cfg: ModelConfig, arithmetic: str, precision: str, seed: int = 3, A: int = 5, B: int = 12):
    """TD loss (A,) and every gradient, flattened, of generic parameters in float64 cast to the precision."""
    gen = torch.Generator().manual_seed(seed)
    model = Model(replace(cfg, precision=precision), arithmetic=arithmetic)
    base = Model(replace(cfg, precision="complex128")).init_params(range(A))
    params = {k: (v + 0.5 * torch.randn(v.shape, generator=gen, dtype=v.dtype)).to(model.dtype).requires_grad_(True)
              for k, v in base.items()}
    d = cfg.input_dim
    s, s2 = (torch.randn(A, B, d, generator=gen, dtype=torch.float64).to(model.dtype) for _ in range(2))
    a = torch.randint(0, cfg.n_actions, (A, B), generator=gen)
    r, done = torch.ones(A, B, dtype=model.dtype), (torch.rand(A, B, generator=gen) < 0.2).to(model.dtype)
    target = {k: v.detach() * 0.9 for k, v in params.items()}
    out = []
    for tgt in (None, target):  # C = 1 (one forward of s and s') and C > 1
        loss = td_loss(model, params, tgt, (s, a, r, s2, done), 0.99)
        grads = torch.autograd.grad(loss.sum(), list(params.values()))
        out.append((loss.double(), torch.cat([g.double().flatten() for g in grads])))
    return out


@pytest.mark.parametrize("family,n,d,ent", CASES, ids=[f"{f}-n{n}-{e}" for f, n, d, e in CASES])
def test_fast_is_within_its_tolerance_of_exact_and_complex128(family, n, d, ent):
    cfg = ModelConfig(family=family, n_qubits=n, n_layers=5, input_dim=d, observables=_observables(n),
                      entanglement=ent)
    ref = _loss_and_grads(cfg, "exact", "complex128")
    fast64 = _loss_and_grads(cfg, "fast", "complex128")
    fast32 = _loss_and_grads(cfg, "fast", "complex64")
    exact32 = _loss_and_grads(cfg, "exact", "complex64")
    for (lr, gr), (l64, g64), (l32, g32), (le, ge) in zip(ref, fast64, fast32, exact32):
        assert (l64 - lr).abs().max() < FLOAT64 and (g64 - gr).abs().max() < FLOAT64
        assert (l32 - lr).abs().max() < FLOAT32 and (g32 - gr).abs().max() < FLOAT32
        assert (le - lr).abs().max() < FLOAT32 and (ge - gr).abs().max() < FLOAT32  # exact's own error: the same order
        assert (l32 - le).abs().max() < FLOAT32 and (g32 - ge).abs().max() < FLOAT32


def test_fast_computes_every_paper_family_and_uqc_above_four_qubits_with_its_own_backward():
    for name in circuits.names():
        cfg = ModelConfig(family=name, n_qubits=1 if name == "uqc_single" else 4,
                          input_dim=4 if name != "uqc_partial" else 8,
                          observables=("Z0",) if name == "uqc_single" else ("Z0Z1", "Z2Z3"))
        assert fast.computes(Model(cfg, arithmetic="fast").family)
    big = Model(ModelConfig(family="uqc_full", n_qubits=8, observables=("Z0", "Z7")), arithmetic="fast")
    assert not fast.computes(big.family)  # the phase chain of study.numerics.simulator, with real block gradients
    gen = torch.Generator().manual_seed(0)
    params = big.init_params(range(2))
    x = torch.randn(2, 4, 4, generator=gen)
    exact = Model(big.config)
    assert torch.equal(big(params, x), exact(params, x))  # the forward is the same chain
    (_, exact_g), (_, fast_g) = (_loss_and_grads(big.config, a, "complex64", A=2, B=4)[0] for a in ("exact", "fast"))
    assert not torch.equal(exact_g, fast_g)  # the backward is not (within FLOAT32: the tolerance test)


# --------------------------------------------------------------------------- the config field


def test_a_bad_arithmetic_is_one_line_naming_the_field():
    for cls in (DQNRunConfig, SupervisedConfig, BarrenPlateauConfig):
        with pytest.raises(ConfigError) as e:
            from_dict(cls, {"arithmetic": "quick"})
        assert str(e.value) == "arithmetic: 'quick' is not one of 'exact', 'fast'"
    with pytest.raises(ConfigError) as e:
        DQNRunConfig(arithmetic="float32")
    assert "\n" not in str(e.value) and str(e.value).startswith("arithmetic='float32': must be 'exact'")
    with pytest.raises(ConfigError, match="arithmetic='fast': the fast arithmetic computes"):
        fast.check(SimpleNamespace(family="toy_product"))  # a family registered later (tests/test_circuits.py)


def test_exact_keeps_every_key_and_fast_is_a_run_of_its_own():
    c = fig3_config("CartPole-v0", 10, agents=2)
    assert c.arithmetic == "exact" and "arithmetic" not in to_dict(c)
    fast_c = replace(c, arithmetic="fast")
    assert to_dict(fast_c)["arithmetic"] == "fast" and match_key("dqn", fast_c) != match_key("dqn", c)
    assert packing.structure_key(fast_c) != packing.structure_key(c)  # fast runs pack only with fast runs
    for key in dict(verify.SAMPLE).values():  # the sampled reference digests keep their names
        info = verify.load_reference(reference_digests(), key)[0]
        assert info["typed"].arithmetic == "exact" and match_key(info["kind"], info["typed"]) == key


def test_the_default_model_computes_as_exact():
    cfg = ModelConfig()
    a, b = Model(cfg), Model(cfg, arithmetic="exact")
    params = a.init_params(range(3))
    x = torch.randn(3, 5, 4, generator=torch.Generator().manual_seed(0))
    assert a.arithmetic == "exact" and torch.equal(a(params, x), b(params, x))
    assert torch.equal(a(params, x), a.rescale(params, a.observables.expectations(a.family.state(params, x.float()))))


# --------------------------------------------------------------------------- layout invariance within fast

EPISODES = 20


@pytest.fixture(scope="module")
def skolik_fast():
    c = replace(fig3_config("CartPole-v0", EPISODES, agents=2), first_agent=1, arithmetic="fast")
    return c, train(c)


def test_fast_learns_and_differs_from_exact_only_by_rounding(skolik_fast):
    c, alone = skolik_fast
    assert alone["loss"].shape[1] > 200 and np.isfinite(alone["returns"]).all()
    exact = train(replace(c, arithmetic="exact", dqn=replace(c.dqn, episodes=3)))
    n = exact["loss"].shape[1]
    assert not np.array_equal(exact["loss"], alone["loss"][:, :n])  # other float bits ...
    np.testing.assert_allclose(exact["loss"][:, 0], alone["loss"][:, 0], rtol=1e-5)  # ... the first step by rounding,
    np.testing.assert_allclose(exact["loss"][:, :20], alone["loss"][:, :20], rtol=1e-2)  # then AMSGrad amplifies it


def test_fast_packed_sharded_and_resumed_equal_alone(skolik_fast, tmp_path):
    c, alone = skolik_fast
    other = replace(c, first_agent=5, agents=1, dqn=replace(c.dqn, target_every=500),
                    model=replace(c.model, input_scaling=False))  # another C, another trainable group
    pack = packing.PackConfig((other, c))
    assert_same(packing.split(pack, packing.execute(pack))[1], alone)
    assert_same(train(replace(c, first_agent=2, agents=1)), alone, slice(1, 2))  # a one-agent shard

    class Killed(Exception):
        pass

    class KillAfterSave(Checkpoint):
        def tick(self, stack) -> None:
            if not self.saves and stack.state.total_steps >= int(alone["agent_steps"].sum()) // 2:
                self.save(stack)
                raise Killed

    ck = tmp_path / "checkpoint.pt"
    with pytest.raises(Killed):
        train(c, checkpoint=KillAfterSave(ck, interval_s=1e9))
    assert_same(train(c, checkpoint=Checkpoint(ck, interval_s=1e9)), alone)


def test_fast_uqc_pack_with_the_ring_on_and_off_equals_alone():
    from study.base.paths import project_root
    from study.pipeline.sweep import load_sweep

    (c,) = [r.config for r in load_sweep(project_root() / "params" / "entanglement.yaml", "paper").runs
            if r.config.env == "CartPole-v0" and r.config.model.family == "uqc_partial"
            and r.config.model.n_qubits == 4 and not r.config.model.entanglement]
    c = replace(c, agents=1, first_agent=4, arithmetic="fast", dqn=replace(c.dqn, episodes=EPISODES))
    ring = replace(c, first_agent=0, model=replace(c.model, entanglement=True))
    pack = packing.PackConfig((ring, c))
    assert packing.settings(pack).entangled is not None
    assert_same(packing.split(pack, packing.execute(pack))[1], train(c))


# --------------------------------------------------------------------------- verify


def test_verify_with_fast_retrains_and_compares_statistically():
    key = dict(verify.SAMPLE)["target_period"]
    result = verify.check(reference_digests(), "target_period", key, episodes=2, overrides={"arithmetic": "fast"})
    assert result.ok, result.line
    assert "another computation (retrained with arithmetic=fast" in result.line
    assert "statistically equivalent" in result.line
    bad = verify.check(reference_digests(), "target_period", key, episodes=2, overrides={"arithmetic": "quick"})
    assert not bad.ok and bad.line.endswith("config.arithmetic: 'quick' is not one of 'exact', 'fast'")


def test_fast_phase_chain_alone_sharded_and_in_agent_slices_gives_the_same_bits(monkeypatch):
    from study.base.paths import project_root
    from study.numerics import simulator
    from study.pipeline.sweep import load_sweep

    (c,) = [r.config for r in load_sweep(project_root() / "params" / "qubit_scaling.yaml", "paper").runs
            if r.config.env == "CartPole-v0" and r.config.model.n_qubits == 6]
    c = replace(c, agents=3, arithmetic="fast", dqn=replace(c.dqn, episodes=3))
    alone = train(c)
    assert alone["loss"].shape[1] > 30
    assert_same(train(replace(c, first_agent=1, agents=1)), alone, slice(1, 2))  # a one-agent shard
    monkeypatch.setattr(simulator, "CHAIN_BYTES", 1)  # every agent a slice of its own
    assert_same(train(c), alone)
