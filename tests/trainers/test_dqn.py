"""DQN semantics (docs/study.md#s4): lockstep stacks, solve rule, epsilon, truncation, replay, metrics."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from study.base.config import ConfigError, from_dict
from study.numerics import envs
from study.records import metrics
from study.trainers import dqn
from study.trainers.dqn import DQNRunConfig, train
from study.trainers.replay import StackedReplay


def cfg(**kw) -> DQNRunConfig:
    base = {"env": "CartPole-v0", "agents": 2, "seed": 3, "dqn": {"episodes": 4}, "model": {"n_layers": 2}}
    for k, v in kw.items():
        if isinstance(v, dict):
            base[k] = {**base.get(k, {}), **v}
        else:
            base[k] = v
    return from_dict(DQNRunConfig, base)


def test_agent_in_stack_equals_agent_alone():
    # complex128: batched matmuls of different shapes round differently in the last bit, and float32
    # rounding would compound over hundreds of updates; in double precision it stays below 1e-6.
    model = {"n_layers": 2, "precision": "complex128"}
    stack = train(cfg(agents=4, dqn={"episodes": 5}, model=model))
    for k in range(4):
        alone = train(cfg(agents=1, first_agent=k, dqn={"episodes": 5}, model=model))
        np.testing.assert_array_equal(stack["returns"][k], alone["returns"][0])
        n = int(np.sum(~np.isnan(alone["loss"][0])))
        assert n > 0
        np.testing.assert_allclose(stack["loss"][k, :n], alone["loss"][0, :n], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(
            stack["grad_norm_total"][k, :n], alone["grad_norm_total"][0, :n], rtol=1e-6, atol=1e-7
        )


def test_same_config_same_numbers_and_seed_matters():
    a, b = train(cfg()), train(cfg())
    for key in ("returns", "loss", "grad_norm_total"):
        np.testing.assert_array_equal(a[key], b[key])
    c = train(cfg(seed=4))
    assert not np.array_equal(a["loss"], c["loss"])


def test_training_starts_at_first_step_and_counts_steps():
    m = train(cfg(agents=1, dqn={"episodes": 2, "update_every": 1}))
    steps = int(m["agent_steps"][0])
    assert steps == int(m["lengths"][0].sum())
    # One update per environment step, the first one with a single stored transition.
    assert int(np.sum(~np.isnan(m["loss"][0]))) == steps
    assert m["train_env_step"][0, 0] == 1
    m5 = train(cfg(agents=1, dqn={"episodes": 2, "update_every": 5}))
    assert int(np.sum(~np.isnan(m5["loss"][0]))) == int(m5["agent_steps"][0]) // 5
    np.testing.assert_array_equal(m5["train_env_step"][0][:3], [5, 10, 15])


def test_grad_norm_total_combines_groups_and_includes_fixed_groups():
    m = train(cfg(agents=1, model={"n_layers": 2, "input_scaling": False, "output_scaling": False}))
    groups = [m[f"grad_norm_{g}"][0] for g in ("variational", "input_scaling", "output_scaling")]
    total = np.sqrt(sum(g**2 for g in groups))
    valid = ~np.isnan(total)
    np.testing.assert_allclose(m["grad_norm_total"][0][valid], total[valid], rtol=1e-5)
    # Fixed groups still report their gradient (docs/study.md#s4), which is not zero in general.
    assert np.nanmax(m["grad_norm_output_scaling"][0]) > 0


def test_fixed_groups_never_change():
    c = cfg(agents=2, model={"n_layers": 2, "input_scaling": False, "output_scaling": False})
    model = dqn.Model(c.model)
    opt_names = model.trainable_groups()
    assert opt_names == ("variational",)
    params = model.init_params([1, 2])
    before = {k: v.clone() for k, v in params.items()}
    opt = dqn.StackedAMSGrad(params, {"theta": 0.001})
    grads = {k: torch.ones_like(v) for k, v in params.items()}
    opt.step(params, grads, torch.tensor([True, False]))
    assert torch.equal(params["lam"], before["lam"]) and torch.equal(params["w_out"], before["w_out"])
    assert not torch.equal(params["theta"][0], before["theta"][0])
    assert torch.equal(params["theta"][1], before["theta"][1])


def test_solve_rule_freezes_agent_but_it_keeps_acting(monkeypatch):
    # A threshold every return reaches: agents solve after exactly `solve_window` episodes.
    spec = envs.ENVS["CartPole-v0"]
    monkeypatch.setattr(dqn, "env_spec", lambda env_id: envs.EnvSpec(spec.id, 4, 2, 200, 1.0, spec.episode_fraction))
    m = train(cfg(agents=2, dqn={"episodes": 8, "solve_window": 3}))
    np.testing.assert_array_equal(m["solved_episode"], [2, 2])
    # No updates after the solve: the series stops at the steps taken in the first 3 episodes.
    for k in range(2):
        steps_to_solve = int(m["lengths"][k, :3].sum())
        assert int(np.sum(~np.isnan(m["loss"][k]))) == steps_to_solve
    # ...but the agent still plays all its episodes.
    assert not np.isnan(m["returns"]).any()
    assert (m["lengths"][:, 3:] > 0).all()


def test_no_solve_when_stop_when_solved_off(monkeypatch):
    spec = envs.ENVS["CartPole-v0"]
    monkeypatch.setattr(dqn, "env_spec", lambda env_id: envs.EnvSpec(spec.id, 4, 2, 200, 1.0, spec.episode_fraction))
    m = train(cfg(agents=1, dqn={"episodes": 5, "solve_window": 2, "stop_when_solved": False}))
    assert m["solved_episode"][0] == -1
    assert int(np.sum(~np.isnan(m["loss"][0]))) == int(m["agent_steps"][0])


def test_truncation_is_terminal_by_default_and_bootstraps_with_switch(monkeypatch):
    stored = {}
    real_add = StackedReplay.add

    def spy(self, idx, s, a, r, s2, done):
        stored.setdefault(id(self), []).append(done.clone())
        return real_add(self, idx, s, a, r, s2, done)

    monkeypatch.setattr(StackedReplay, "add", spy)
    # Acrobot with random-ish play almost never terminates in 500 steps: the last step is a truncation.
    c = {"env": "Acrobot-v1", "agents": 1, "dqn": {"episodes": 1, "update_every": 50, "batch_size": 2},
         "model": {"n_layers": 1, "observables": ["Z0", "Z1Z2", "Z3"], "rescaling": "expectation"}}
    m = train(from_dict(DQNRunConfig, c))
    if m["lengths"][0, 0] != 500:
        pytest.skip("episode terminated before the time limit")
    dones = torch.cat(list(stored.values())[0])
    assert dones[-1] == 1.0 and dones[:-1].sum() == 0
    stored.clear()
    c["dqn"]["bootstrap_truncation"] = True
    train(from_dict(DQNRunConfig, c))
    dones = torch.cat(list(stored.values())[0])
    assert dones.sum() == 0


def test_epsilon_decays_per_episode_and_stops_at_solve(monkeypatch):
    spec = envs.ENVS["CartPole-v0"]
    monkeypatch.setattr(dqn, "env_spec", lambda env_id: envs.EnvSpec(spec.id, 4, 2, 200, 1.0, spec.episode_fraction))
    m = train(cfg(agents=1, dqn={"episodes": 7, "solve_window": 4, "epsilon_decay": 0.5, "epsilon_min": 0.1}))
    # Episodes 0..3 are played with 1, 0.5, 0.25, 0.125; the solve after episode 3 stops the decay.
    np.testing.assert_allclose(m["epsilon"][0], [1, 0.5, 0.25, 0.125, 0.1, 0.1, 0.1])
    assert m["solved_episode"][0] == 3


def test_epsilon_stops_decaying_at_solve_not_at_min(monkeypatch):
    spec = envs.ENVS["CartPole-v0"]
    monkeypatch.setattr(dqn, "env_spec", lambda env_id: envs.EnvSpec(spec.id, 4, 2, 200, 1.0, spec.episode_fraction))
    m = train(cfg(agents=1, dqn={"episodes": 6, "solve_window": 2, "epsilon_decay": 0.5, "epsilon_min": 0.01}))
    np.testing.assert_allclose(m["epsilon"][0], [1, 0.5, 0.25, 0.25, 0.25, 0.25])


def test_replay_is_fifo_and_samples_with_replacement():
    rb = StackedReplay(agents=2, capacity=3, features=1, dtype=torch.float64, device="cpu")
    for t in range(5):
        x = torch.tensor([[float(t)], [float(10 + t)]], dtype=torch.float64)
        rb.add(np.array([0, 1]), x, torch.tensor([0, 1]), torch.tensor([t, t], dtype=torch.float64), x,
               torch.zeros(2, dtype=torch.float64))
    assert list(rb.size) == [3, 3]
    assert sorted(rb.r[0].tolist()) == [2.0, 3.0, 4.0]  # the two oldest were overwritten
    s, a, r, s2, d = rb.sample(np.array([1]), np.array([[0, 0, 0]]))
    assert s.shape == (1, 3, 1) and torch.all(s == s[0, 0])


def test_td_loss_matches_hand_computation():
    c = cfg(agents=1)
    model = dqn.Model(c.model)
    p = model.init_params([5])
    s = torch.randn(1, 3, 4, dtype=torch.float32)
    s2 = torch.randn(1, 3, 4, dtype=torch.float32)
    a = torch.tensor([[0, 1, 1]])
    r = torch.tensor([[1.0, 0.0, 1.0]])
    done = torch.tensor([[0.0, 1.0, 0.0]])
    loss = dqn.td_loss(model, p, p, (s, a, r, s2, done), 0.9)
    q, q2 = model(p, s)[0], model(p, s2)[0]
    y = r[0] + 0.9 * q2.max(-1).values * (1 - done[0])
    expected = ((y - q[torch.arange(3), a[0]]) ** 2).mean()
    assert torch.allclose(loss[0], expected)


@pytest.mark.parametrize(
    "patch, key",
    [
        ({"env": "Pong-v5"}, "env"),
        ({"dqn": {"batch_size": -1}}, "dqn.batch_size"),
        ({"dqn": {"batchsize": 3}}, "dqn.batchsize"),
        ({"agents": 0}, "agents"),
        ({"model": {"observables": ["Z0", "Z1", "Z2"]}}, "model.observables"),
        ({"dqn": {"episodes": "ten"}}, "dqn.episodes"),
    ],
)
def test_bad_run_configs_name_the_key(patch, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        cfg(**patch)


def test_acrobot_preprocessing_ranges():
    obs = np.array([math.cos(0.5), math.sin(0.5), math.cos(-2.0), math.sin(-2.0), -4 * math.pi, 9 * math.pi])
    f = envs.preprocess("Acrobot-v1", obs, "uqc_full")
    np.testing.assert_allclose(f, [0.5, 2.0, 0.0, 2 * math.pi])
    cart = np.array([0.1, -2.0, 0.05, 3.0])
    np.testing.assert_allclose(envs.preprocess("CartPole-v0", cart, "skolik_baseline"), np.arctan(cart))
    np.testing.assert_allclose(envs.preprocess("CartPole-v0", cart, "uqc_full"), cart)


def test_gradient_stats_cut_where_the_first_agent_stops_training():
    norms = np.array([[1.0, 2.0, 3.0, np.nan], [3.0, 4.0, 5.0, 6.0]])
    mean, var = metrics.gradient_stats(norms, window=1)
    np.testing.assert_allclose(mean, [2.0, 3.0, 4.0])
    np.testing.assert_allclose(var, [1.0, 1.0, 1.0])
    # The first agent to stop (solved, or done with its episodes) sets the cut.
    mean_2, _ = metrics.gradient_stats(norms, window=2)
    np.testing.assert_allclose(mean_2, [2.0, 2.5, 3.5])
    mean_nocut, _ = metrics.gradient_stats(norms, window=2, before_solve=False)
    np.testing.assert_allclose(mean_nocut, [2.0, 2.5, 3.5, 5.0])
    np.testing.assert_allclose(metrics.rolling_mean(np.array([1.0, 2.0, 3.0, 4.0]), 2), [1, 1.5, 2.5, 3.5])
