"""Supervised make_classification study (docs/study.md#s8): data, stacked training and metrics.

Claim 10 is tested in test_verdict.py."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from study.base.config import ConfigError, from_dict
from study.numerics.models import Model
from study.numerics.optim import LearningRates, StackedAMSGrad, param_learning_rates
from study.trainers import supervised as sv


def tiny(**kw) -> sv.SupervisedConfig:
    base = dict(qubits=(2, 4), models=3, epochs=2, n_samples=60, batch_size=16, precision="complex128")
    return sv.SupervisedConfig(**{**base, **kw})


# --------------------------------------------------------------------------- config and data


def test_config_defaults_match_spec():
    c = sv.SupervisedConfig()
    assert c.qubits == (2, 4, 6, 8, 10, 12) and c.models == 10 and c.batch_size == 32 and c.n_samples == 500
    assert c.families == ("skolik_reuploading", "uqc_full") and c.n_layers == 5
    assert (c.lr.variational, c.lr.input_scaling, c.lr.output_scaling) == (0.001, 0.001, 0.1)


@pytest.mark.parametrize(
    "data, key",
    [
        ({"epochz": 3}, "epochz"),
        ({"qubits": [3]}, "qubits"),
        ({"families": ["skolik_baseline"]}, "families"),
        ({"validation_fraction": 1.0}, "validation_fraction"),
        ({"lr": {"output_scaling": 0}}, "lr.output_scaling"),
        ({"models": 0}, "models"),
    ],
)
def test_config_rejects_bad_input_naming_the_key(data, key):
    with pytest.raises(ConfigError, match=key):
        from_dict(sv.SupervisedConfig, data)


@pytest.mark.parametrize("n", [2, 4, 12])
def test_dataset_is_seeded_stratified_and_standardised(n):
    d = sv.make_dataset(n, 500, 0.2, seed=0)
    assert d.x_train.shape == (400, n) and d.x_val.shape == (100, n)
    assert set(np.unique(d.y_train)) == {0, 1}
    assert abs(d.y_train.mean() - d.y_val.mean()) < 0.02  # stratified split
    np.testing.assert_allclose(d.x_train.mean(0), 0, atol=1e-12)
    np.testing.assert_allclose(d.x_train.std(0), 1, atol=1e-12)
    again = sv.make_dataset(n, 500, 0.2, seed=0)
    np.testing.assert_array_equal(again.x_val, d.x_val)
    assert not np.allclose(sv.make_dataset(n, 500, 0.2, seed=1).x_train[:5], d.x_train[:5])


def test_informative_choice():
    two = sv.make_dataset(6, 500, 0.2, seed=0)
    allinf = sv.make_dataset(6, 500, 0.2, seed=0, informative="all")
    # Redundant features are linear combinations of the two informative ones: rank 2 + 2 noise features.
    assert np.linalg.matrix_rank(two.x_train, tol=1e-6) == 4
    assert np.linalg.matrix_rank(allinf.x_train, tol=1e-6) == 6
    assert np.linalg.matrix_rank(sv.make_dataset(2, 500, 0.2, seed=0).x_train, tol=1e-6) == 2
    with pytest.raises(ConfigError, match="informative"):
        from_dict(sv.SupervisedConfig, {"informative": "some"})


def test_models_are_the_spec_s8_models():
    c = sv.SupervisedConfig()
    sk, uq = sv.model_config(c, "skolik_reuploading", 6), sv.model_config(c, "uqc_full", 6)
    assert sk.observables == uq.observables == ("Z0Z1Z2", "Z3Z4Z5")
    assert sv.half_z_observables(2) == ("Z0", "Z1")
    for m in (sk, uq):
        assert (m.n_qubits, m.input_dim, m.n_layers, m.init, m.rescaling) == (6, 6, 5, "paper", "skolik")
        assert m.input_scaling and m.output_scaling


def test_mse_is_against_the_one_hot_label():
    q = torch.tensor([[[0.2, 0.9], [0.5, 0.5]]])
    y = torch.tensor([[1, 0]])
    expected = ((0.2 - 0) ** 2 + (0.9 - 1) ** 2 + (0.5 - 1) ** 2 + (0.5 - 0) ** 2) / 4
    assert float(sv.mse(q, y)[0]) == pytest.approx(expected)


# --------------------------------------------------------------------------- training


def test_stacked_training_equals_training_each_model_alone():
    """Model k of the stack follows exactly the trajectory of a stack holding only model k."""
    cfg = tiny(qubits=(4,), epochs=1)
    data = sv.make_dataset(4, cfg.n_samples, cfg.validation_fraction, cfg.seed)
    model = Model(sv.model_config(cfg, "uqc_full", 4))
    seeds = [sv.derive_seed(cfg.seed, 2, 1, 4, k) for k in range(cfg.models)]
    shuffles = [sv.derive_seed(cfg.seed, 3, 1, 4, k) for k in range(cfg.models)]
    x = torch.as_tensor(data.x_train)
    y = torch.as_tensor(data.y_train)

    def run(ks):
        params = model.init_params([seeds[k] for k in ks])
        lrs = param_learning_rates(model, cfg.lr)
        opt = StackedAMSGrad(params, lrs)
        perm = torch.stack([torch.randperm(len(x), generator=torch.Generator().manual_seed(shuffles[k])) for k in ks])
        for i in range(0, len(x), cfg.batch_size):
            idx = perm[:, i : i + cfg.batch_size]
            leaves = {k: v.detach().requires_grad_(True) for k, v in params.items()}
            loss = sv.mse(model(leaves, x[idx]), y[idx])
            grads = dict(zip(leaves, torch.autograd.grad(loss.sum(), list(leaves.values()))))
            opt.step(params, grads, torch.ones(len(ks), dtype=torch.bool))
        return params

    together = run(list(range(cfg.models)))
    alone = run([1])
    for name in together:
        torch.testing.assert_close(together[name][1], alone[name][0], rtol=1e-10, atol=1e-12)
    # ...and train() is that procedure: same final accuracy as evaluating the stack trained here.
    res = sv.train(cfg, "uqc_full", 4, data)
    acc, _ = sv.evaluate(model, together, torch.as_tensor(data.x_val), torch.as_tensor(data.y_val))
    np.testing.assert_allclose(res["val_acc"][-1], acc)


def test_execute_keys_shapes_progress_and_determinism():
    calls = []
    cfg = tiny()
    m = sv.execute(cfg, progress=lambda done, total, **kw: calls.append((done, total, kw)))
    assert list(m["qubits"]) == [2, 4]
    for fam in cfg.families:
        for key in sv.METRICS:
            assert m[f"{fam}.{key}"].shape == (2, 2, 3) and np.all(np.isfinite(m[f"{fam}.{key}"]))
        assert m[f"{fam}.grad_norm_var"].shape == (2, 2)
        assert np.all((m[f"{fam}.val_acc"] >= 0) & (m[f"{fam}.val_acc"] <= 1))
    assert [c[0] for c in calls] == list(range(1, 9)) and all(c[1] == 8 for c in calls)
    assert calls[0][2] == {"family": "skolik_reuploading", "n": 2, "epoch": 1}
    again = sv.execute(cfg)
    for key in m:
        np.testing.assert_array_equal(again[key], m[key])
    # Independently initialised models differ.
    assert np.ptp(m["uqc_full.grad_norm"][0, 0]) > 0


def test_training_learns_an_easy_problem():
    cfg = sv.SupervisedConfig(qubits=(2,), models=2, epochs=15, n_samples=200, families=("uqc_full",),
                              lr=LearningRates(variational=0.05, input_scaling=0.05))
    m = sv.execute(cfg)
    assert m["uqc_full.mse"][0, -1].mean() < m["uqc_full.mse"][0, 0].mean()
    assert m["uqc_full.train_acc"][0, -1].mean() > 0.75


def test_work_and_estimate():
    cfg = tiny()
    w = sv.work(cfg)
    # 48 training points in batches of 16: 3 steps; 2 families x 2 n x 2 epochs.
    assert w == {"runs": 1, "agents": 12, "epochs": 2, "steps": 24, "circuits": 8 * 3 * (48 + 60)}
    est = sv.estimate_seconds(cfg)
    assert 0 < est < 120
    assert sv.estimate_seconds(tiny(epochs=4)) == pytest.approx(2 * est)


def test_gradient_norm_without_the_output_weight():
    """grad_norm_body leaves w_out out: never above the full norm, its per-step variance per epoch too."""
    cfg = tiny()
    m = sv.execute(cfg)
    for fam in cfg.families:
        full, body = m[f"{fam}.grad_norm"], m[f"{fam}.grad_norm_body"]
        assert body.shape == full.shape and np.all(body > 0) and np.all(body < full)
        assert m[f"{fam}.grad_norm_body_var"].shape == (2, 2) and np.all(m[f"{fam}.grad_norm_body_var"] >= 0)


def test_committed_supervised_digests_keep_their_config_hash():
    """The trainer's new series change no config field: the reference runs keep their keys."""
    import json
    from pathlib import Path

    from study.records.store import config_hash

    folder = Path(__file__).resolve().parents[2] / "reports" / "paper" / "digests"
    infos = [json.loads(p.read_text()) for p in folder.glob("*.json") if p.name != "index.json"]
    runs = [i for i in infos if isinstance(i, dict) and i.get("kind") == "supervised"]
    assert runs and all(config_hash("supervised", i["config"]) == i["key"] for i in runs)


@pytest.mark.parametrize("batches, alike", [("shared", True), ("per_model", False)])
def test_shared_batches_leave_only_the_initialisation_to_differ(monkeypatch, batches, alike):
    """With every model given the same initial parameters, shared batches train them identically; per-model
    batches do not."""
    first = Model.init_params
    monkeypatch.setattr(Model, "init_params", lambda self, seeds, device: first(self, [seeds[0]] * len(seeds), device))
    m = sv.execute(tiny(batches=batches, families=("uqc_full",)))
    spread = np.ptp(m["uqc_full.mse"], axis=-1)  # over models, per (n, epoch)
    assert np.all(spread == 0) if alike else np.all(spread > 0)


def test_batches_rejects_an_unknown_choice():
    with pytest.raises(ConfigError, match="batches"):
        from_dict(sv.SupervisedConfig, {"batches": "some"})


def test_data_seed_draws_another_dataset_for_the_same_models():
    base, other = sv.execute(tiny(families=("uqc_full",))), sv.execute(tiny(families=("uqc_full",), data_seed=1))
    same = sv.execute(tiny(families=("uqc_full",), data_seed=0))  # the master seed's own data
    for key in base:
        np.testing.assert_array_equal(same[key], base[key])
    assert not np.array_equal(other["uqc_full.val_mse"], base["uqc_full.val_mse"])
