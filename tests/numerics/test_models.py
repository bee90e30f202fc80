"""study.numerics.models against the PennyLane oracle (docs/study.md#s1), config errors,
StackedAMSGrad (docs/study.md#s2)."""
from __future__ import annotations

import math

import pytest
import torch

from study import pennylane_ref as oracle
from study.base.config import ConfigError, from_dict
from study.numerics import circuits
from study.numerics.models import ModelConfig, build_model
from study.numerics.optim import StackedAMSGrad


def observables_for(n: int) -> list[str]:
    """Several Pauli strings on n qubits, X/Y strings included."""
    if n == 1:
        return ["Z0", "X0", "Y0"]
    obs = ["Z0", "X0X1", f"Y0Z{n - 1}", f"X{n - 1}Y{n - 2}"]
    if n >= 3:
        obs += ["Y0Z2", "".join(f"Z{q}" for q in range(n)), "X0Y1Z2"]
    return obs


def input_dim(family: str, n: int) -> int | None:
    """The first input size the family accepts on n qubits (d != n preferred, to catch mixed-up axes); None if none."""
    for d in (4 if n % 2 else 3, 2 * n, n):
        try:
            ModelConfig(family=family, n_qubits=n, input_dim=d, observables=("Z0",))
            return d
        except ConfigError:
            continue
    return None


def make_config(family: str, n: int, L: int, entanglement: bool = True, **kw) -> dict:
    cfg = dict(family=family, n_qubits=n, n_layers=L, input_dim=input_dim(family, n), observables=observables_for(n),
               entanglement=entanglement)
    cfg.update(kw)
    return cfg


def random_params(model, A: int, gen: torch.Generator, dtype=torch.float32) -> dict[str, torch.Tensor]:
    """Generic (not initialisation) parameters, so no gate is trivially the identity."""
    out = {}
    for name, shape in model.shapes().items():
        lo, hi = {"w": (-1.0, 1.0), "lam": (-2.0, 2.0), "w_out": (0.5, 2.0)}.get(name, (-math.pi, math.pi))
        out[name] = (lo + (hi - lo) * torch.rand((A, *shape), generator=gen, dtype=torch.float64)).to(dtype)
    return out


def study_values_and_grads(model, params, x, weights):
    leaves = {k: v.detach().clone().requires_grad_(True) for k, v in params.items()}
    e = model.expectations(leaves, x)
    q = model.rescale(leaves, e)
    grads = torch.autograd.grad((q * weights).sum(), list(leaves.values()))
    return e.detach(), q.detach(), dict(zip(leaves, grads))


def oracle_values_and_grads(config, params, x, weights):
    leaves = {k: v.detach().double().clone().requires_grad_(True) for k, v in params.items()}
    A, B = x.shape[:2]
    es, qs = [], []
    for k in range(A):
        es.append(torch.stack([oracle.expectations(config, leaves, k, x[k, b].double()) for b in range(B)]))
        qs.append(torch.stack([oracle.q_values(config, leaves, k, x[k, b].double()) for b in range(B)]))
    e, q = torch.stack(es), torch.stack(qs)
    grads = torch.autograd.grad((q * weights.double()).sum(), list(leaves.values()))
    return e.detach(), q.detach(), dict(zip(leaves, grads))


# Every registered family on every (n, L, entanglement) it accepts; together every n = 1..6 and L = 1..5.
CASES = [(1, 1, True), (1, 2, False), (1, 3, True), (1, 4, True), (1, 5, True), (2, 2, True), (3, 5, True),
         (4, 4, True), (5, 3, True), (6, 2, True), (2, 5, False), (4, 3, False), (6, 1, False)]
GRID = [(f, n, L, e) for f in circuits.names() for n, L, e in CASES if input_dim(f, n) is not None]


def test_grid_covers_every_family_n_and_L():
    assert {g[0] for g in GRID} == set(circuits.names()) == set(oracle.GATES)
    assert {g[1] for g in GRID} == set(range(1, 7))
    assert {g[2] for g in GRID} == set(range(1, 6))
    for fam in circuits.names():
        multi = [g for g in GRID if g[0] == fam and g[1] > 1]
        assert not multi or {g[3] for g in multi} == {True, False}


@pytest.mark.parametrize("family,n,L,ent", GRID, ids=[f"{f}-n{n}-L{L}-{'ent' if e else 'prod'}" for f, n, L, e in GRID])
def test_values_and_gradients_match_pennylane(family, n, L, ent):
    gen = torch.Generator().manual_seed(1000 * n + 10 * L + ent)
    rescaling = "skolik" if (n + L) % 2 else "expectation"
    cfg = make_config(family, n, L, ent, rescaling=rescaling)
    model = build_model(cfg)
    A, B = 2, 2
    params = random_params(model, A, gen)
    x = 2 * torch.rand((A, B, model.config.input_dim), generator=gen) - 1
    weights = 2 * torch.rand((A, B, model.config.n_actions), generator=gen) - 1
    e, q, g = study_values_and_grads(model, params, x, weights)
    e_ref, q_ref, g_ref = oracle_values_and_grads(model.config, params, x, weights)
    assert e.dtype == torch.float32
    torch.testing.assert_close(e.double(), e_ref, atol=1e-5, rtol=0)
    torch.testing.assert_close(q.double(), q_ref, atol=1e-5, rtol=0)
    for k in g_ref:
        torch.testing.assert_close(g[k].double(), g_ref[k], atol=1e-5, rtol=0, msg=lambda m, k=k: f"grad {k}: {m}")


def test_complex128_matches_oracle_tightly():
    cfg = make_config("skolik_reuploading", 4, 3, precision="complex128")
    model = build_model(cfg)
    gen = torch.Generator().manual_seed(7)
    params = random_params(model, 2, gen, dtype=torch.float64)
    x = torch.rand((2, 2, 4), generator=gen, dtype=torch.float64)
    weights = torch.rand((2, 2, model.config.n_actions), generator=gen, dtype=torch.float64)
    e, q, g = study_values_and_grads(model, params, x, weights)
    assert e.dtype == torch.float64
    e_ref, q_ref, g_ref = oracle_values_and_grads(model.config, params, x, weights)
    torch.testing.assert_close(q, q_ref, atol=1e-12, rtol=0)
    for k in g_ref:
        torch.testing.assert_close(g[k], g_ref[k], atol=1e-12, rtol=0)
    # ... and complex64 agrees with it to single precision.
    model32 = build_model({**cfg, "precision": "complex64"})
    _, q32, g32 = study_values_and_grads(model32, {k: v.float() for k, v in params.items()}, x.float(), weights.float())
    torch.testing.assert_close(q32.double(), q, atol=1e-5, rtol=0)
    for k in g:
        torch.testing.assert_close(g32[k].double(), g[k], atol=1e-5, rtol=0)


@pytest.mark.parametrize("family", ["skolik_reuploading", "uqc_full", "uqc_partial"])
def test_agent_in_stack_equals_agent_alone(family):
    model = build_model(make_config(family, 4, 3))
    gen = torch.Generator().manual_seed(3)
    A, B = 5, 6
    params = random_params(model, A, gen)
    x = torch.randn((A, B, model.config.input_dim), generator=gen)
    weights = torch.randn((A, B, model.config.n_actions), generator=gen)
    _, q, g = study_values_and_grads(model, params, x, weights)
    for k in (0, 2, 4):
        alone = {n: v[k : k + 1] for n, v in params.items()}
        _, qk, gk = study_values_and_grads(model, alone, x[k : k + 1], weights[k : k + 1])
        torch.testing.assert_close(q[k : k + 1], qk, atol=1e-6, rtol=0)
        for n in g:
            torch.testing.assert_close(g[n][k : k + 1], gk[n], atol=1e-6, rtol=0)


def test_init_params_follow_spec():
    model = build_model(make_config("skolik_reuploading", 4, 5))
    p = model.init_params([0, 1, 2])
    assert p["theta"].shape == (3, 6, 4, 2) and p["lam"].shape == (3, 5, 4)
    assert float(p["theta"].min()) >= 0 and float(p["theta"].max()) <= math.pi
    assert torch.all(p["lam"] == 1) and torch.all(p["w_out"] == 1)
    assert not torch.equal(p["theta"][0], p["theta"][1])  # one generator per seed
    torch.testing.assert_close(model.init_params([1])["theta"][0], p["theta"][1])


def test_cuda_matches_cpu():
    if not torch.cuda.is_available():
        pytest.skip("torch.cuda is not available")
    model = build_model(make_config("uqc_full", 5, 3))
    gen = torch.Generator().manual_seed(11)
    params = random_params(model, 3, gen)
    x = torch.randn((3, 4, model.config.input_dim), generator=gen)
    weights = torch.randn((3, 4, model.config.n_actions), generator=gen)
    e, q, g = study_values_and_grads(model, params, x, weights)
    on_gpu = {k: v.cuda() for k, v in params.items()}
    e_c, q_c, g_c = study_values_and_grads(model, on_gpu, x.cuda(), weights.cuda())
    assert q_c.is_cuda
    torch.testing.assert_close(q_c.cpu(), q, atol=1e-5, rtol=0)
    for k in g:
        torch.testing.assert_close(g_c[k].cpu(), g[k], atol=1e-5, rtol=0)


# --------------------------------------------------------------------------- configs


BAD = [
    (dict(family="uqc_partial", n_qubits=3, input_dim=4, observables=["Z0"]), "model.input_dim"),
    (dict(family="uqc_full", n_qubits=2, observables=["Z0", "Z2"]), "model.observables"),
    (dict(family="skolik_reuploading", n_qubits=4, observables=["X0Y4"]), "model.observables"),
    (dict(family="qcnn"), "model.family"),
    (dict(rescaling="softmax"), "model.rescaling"),
    (dict(family="uqc_full", n_qubits=0, observables=["Z0"]), "model.n_qubits"),
    (dict(n_layers=0), "model.n_layers"),
    (dict(n_layer=5), "model.n_layer"),
    (dict(family="uqc_single", n_qubits=2, observables=["Z0"]), "model.n_qubits"),
    (dict(family="skolik_baseline", n_qubits=4, input_dim=6), "model.n_qubits"),
]


@pytest.mark.parametrize("cfg,key", BAD, ids=[k + "-" + str(i) for i, (_, k) in enumerate(BAD)])
def test_bad_config_names_the_field(cfg, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        build_model(cfg)
    with pytest.raises(ConfigError, match=key.split(".")[1]):
        from_dict(ModelConfig, cfg)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        from_dict(ModelConfig, cfg, "model")


def test_good_config_round_trips():
    cfg = make_config("uqc_partial", 2, 3, False)
    model = build_model(cfg)
    assert model.config.observables == tuple(cfg["observables"]) and model.config.entanglement is False


# --------------------------------------------------------------------------- optimiser


def test_stacked_amsgrad_equals_torch_adam_amsgrad_per_agent():
    """Each agent's trajectory is torch.optim.Adam(amsgrad=True); masked agents freeze (docs/study.md#s2, #s4)."""
    gen = torch.Generator().manual_seed(5)
    A = 5
    shapes = {"theta": (3, 2, 2), "lam": (2, 2), "w_out": (2,)}
    lrs = {"theta": 1e-2, "lam": 1e-3, "w_out": 1e-1}  # lam's group is trainable too, w_out 0.1 (S2)
    params = {k: torch.randn((A, *s), generator=gen) for k, s in shapes.items()}
    fixed = {"extra": torch.randn((A, 3), generator=gen)}  # a name without lr: never changes
    stacked = {**{k: v.clone() for k, v in params.items()}, **{k: v.clone() for k, v in fixed.items()}}
    opt = StackedAMSGrad(stacked, lrs)
    refs = []
    for k in range(A):
        ps = {n: v[k].clone().requires_grad_(True) for n, v in params.items()}
        torch_opt = torch.optim.Adam([{"params": [ps[n]], "lr": lrs[n]} for n in shapes], amsgrad=True)
        refs.append((ps, torch_opt))
    masks = [[1, 1, 1, 1, 0], [1, 0, 1, 1, 0], [0, 0, 0, 0, 0], [1, 0, 0, 1, 0], [1, 1, 0, 1, 0], [1, 0, 1, 1, 0]]
    for mask in masks:
        grads = {n: torch.randn((A, *s), generator=gen) * 3 for n, s in shapes.items()}
        grads["extra"] = torch.randn((A, 3), generator=gen)
        before = {n: {s: t.clone() for s, t in st.items()} for n, st in opt.state.items()}
        opt.step(stacked, grads, torch.tensor(mask, dtype=torch.bool))
        for k, (ps, torch_opt) in enumerate(refs):
            if mask[k]:
                for n in shapes:
                    ps[n].grad = grads[n][k].clone()
                torch_opt.step()
            else:  # masked out: optimiser state untouched too
                for n in shapes:
                    for s in ("m", "v", "vmax"):
                        assert torch.equal(opt.state[n][s][k], before[n][s][k])
    torch.testing.assert_close(stacked["extra"], fixed["extra"], atol=0, rtol=0)
    for k, (ps, torch_opt) in enumerate(refs):
        assert int(opt.steps[k]) == sum(m[k] for m in masks)
        for n in shapes:
            torch.testing.assert_close(stacked[n][k], ps[n].detach(), atol=1e-6, rtol=1e-6)
            st = torch_opt.state[ps[n]]
            if not st:  # never stepped: torch holds no state, ours is still zero
                assert all(not opt.state[n][s][k].any() for s in ("m", "v", "vmax"))
                continue
            torch.testing.assert_close(opt.state[n]["m"][k], st["exp_avg"], atol=1e-6, rtol=1e-6)
            torch.testing.assert_close(opt.state[n]["v"][k], st["exp_avg_sq"], atol=1e-6, rtol=1e-6)
            torch.testing.assert_close(opt.state[n]["vmax"][k], st["max_exp_avg_sq"], atol=1e-6, rtol=1e-6)
            assert int(st["step"]) == int(opt.steps[k])
    assert not torch.equal(stacked["theta"][1], params["theta"][1])  # agent 1 stepped twice
    for n in shapes:  # agent 4 never stepped: parameters exactly as given
        assert torch.equal(stacked[n][4], params[n][4])


# --------------------------------------------------------------------------- fast state path vs gate list


def gate_list_state(model, params, x):
    """The state of Model.circuit's plain gate list, run through study.numerics.simulator.evolve."""
    from study.numerics.simulator import evolve

    return evolve(model.n, model.circuit(params, x), model.cdtype)


STATE_CASES = [
    (fam, n, ent)
    for fam in circuits.names()
    for n, ent in [(1, True), (2, True), (5, False), (7, True), (9, True)]
    if input_dim(fam, n) is not None
]


@pytest.mark.parametrize("family,n,ent", STATE_CASES, ids=[f"{f}-n{n}-{e}" for f, n, e in STATE_CASES])
def test_model_state_equals_gate_list(family, n, ent):
    """Model.state (samples-last form, dense or blocked) is the state of Model.circuit's gates, phase included."""
    model = build_model(make_config(family, n, 3, ent, observables=["Z0"]))
    gen = torch.Generator().manual_seed(n)
    params = random_params(model, 2, gen)
    x = torch.randn((2, 3, model.config.input_dim), generator=gen)
    torch.testing.assert_close(model.state(params, x), gate_list_state(model, params, x), atol=2e-6, rtol=0)


@pytest.mark.parametrize("dense_max,block", [(0, 1), (0, 2), (2, 3)])
@pytest.mark.parametrize("family", ["skolik_baseline", "skolik_reuploading", "uqc_full"])
def test_blocked_paths_match_pennylane(monkeypatch, family, dense_max, block):
    """Every way of applying the shared products (dense, first/middle/last blocks, real views) is exact."""
    import study.numerics.simulator as sim

    monkeypatch.setattr(sim, "DENSE_MAX", dense_max)
    monkeypatch.setattr(sim, "AGENT_BLOCK", block)
    model = build_model(make_config(family, 4, 2, True))
    gen = torch.Generator().manual_seed(block)
    params = random_params(model, 2, gen)
    x = 2 * torch.rand((2, 2, model.config.input_dim), generator=gen) - 1
    weights = 2 * torch.rand((2, 2, model.config.n_actions), generator=gen) - 1
    e, q, g = study_values_and_grads(model, params, x, weights)
    e_ref, q_ref, g_ref = oracle_values_and_grads(model.config, params, x, weights)
    torch.testing.assert_close(q.double(), q_ref, atol=1e-5, rtol=0)
    for k in g_ref:
        torch.testing.assert_close(g[k].double(), g_ref[k], atol=1e-5, rtol=0)


def test_uqc_single_layer_gradients_exist():
    """L = 1: the only RZ acts on |0> (a global phase), yet w and b stay in the graph with zero gradient."""
    model = build_model(make_config("uqc_full", 3, 1))
    params = {k: v.requires_grad_(True) for k, v in random_params(model, 2, torch.Generator().manual_seed(0)).items()}
    q = model(params, torch.randn(2, 4, model.config.input_dim))
    grads = torch.autograd.grad(q.sum(), [params["w"], params["b"], params["phi"]])
    assert grads[0].abs().max() < 1e-6 and grads[1].abs().max() < 1e-6 and grads[2].abs().sum() > 1e-3


@pytest.mark.parametrize("family", ["skolik_baseline", "skolik_reuploading"])
def test_linear_encoding_matches_pennylane(family):
    """``encoding: linear`` (angle lam s, docs/study.md#s1-2) against the oracle, on angles past pi/2 where it and
    atan(lam s) part."""
    cfg = make_config(family, 4, 3, encoding="linear", rescaling="skolik")
    model = build_model(cfg)
    gen = torch.Generator().manual_seed(11)
    params = random_params(model, 2, gen)
    x = 3 * torch.rand((2, 2, 4), generator=gen) - 1.5
    weights = 2 * torch.rand((2, 2, model.config.n_actions), generator=gen) - 1
    e, q, g = study_values_and_grads(model, params, x, weights)
    e_ref, q_ref, g_ref = oracle_values_and_grads(model.config, params, x, weights)
    torch.testing.assert_close(q.double(), q_ref, atol=1e-5, rtol=0)
    for k in g_ref:
        torch.testing.assert_close(g[k].double(), g_ref[k], atol=1e-5, rtol=0, msg=lambda m, k=k: f"grad {k}: {m}")
    atan_q = study_values_and_grads(build_model({**cfg, "encoding": "atan"}), params, x, weights)[1]
    assert (atan_q - q).abs().max() > 1e-2  # the two encodings are different circuits


def test_encoding_keeps_the_keys_of_runs_made_before_it():
    """``encoding: atan`` (the default) is left out of a run's identity, so committed digests keep their keys;
    ``linear`` is a new run; a UQC family refuses ``linear`` in one line."""
    from study.base.config import to_dict
    from study.records.identity import config_hash
    from study.trainers.dqn import DQNRunConfig

    plain = {"model": {"family": "skolik_reuploading"}}
    assert config_hash("dqn", plain) == config_hash("dqn", {"model": {**plain["model"], "encoding": "atan"}})
    assert config_hash("dqn", plain) != config_hash("dqn", {"model": {**plain["model"], "encoding": "linear"}})
    assert "encoding" not in to_dict(from_dict(DQNRunConfig, plain))["model"]
    assert to_dict(from_dict(DQNRunConfig, {"model": {"encoding": "linear"}}))["model"]["encoding"] == "linear"
    with pytest.raises(ConfigError, match="model.encoding='linear'"):
        ModelConfig(family="uqc_full", n_qubits=2, encoding="linear")
