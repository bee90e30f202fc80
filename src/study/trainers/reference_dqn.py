"""One DQN agent, written top to bottom as the paper's Algorithm 1 reads (docs/study.md#s4).

This is the trainer to read first. :func:`train_agent` trains agent k of a ``dqn`` run config alone, with the
project's circuit model (study.numerics.models.Model), a FIFO replay buffer, AMSGrad with one learning rate per
parameter group, the epsilon schedule, the target period C and the solve rule. study.trainers.dqn computes
the same thing for a stack of agents in lockstep, batched and packed for speed; this module is its oracle:
agent k of a ``Stack`` has the same bits as ``train_agent(config, k)`` (tests/trainers/test_reference_dqn.py).

Two details keep the bits equal, both from docs/study.md#s4-layout: the circuit is evaluated on the agent's
parameters stacked twice (torch rounds one matrix otherwise than a batch of them), and AMSGrad's bias
corrections are Python floats, its step size ``1/(1 - beta1^t) * lr``.
"""
from __future__ import annotations

import numpy as np
import torch

from ..base.config import seed_sequence
from ..numerics.envs import env_spec, make_env, preprocess
from ..numerics.models import Model
from ..numerics.optim import param_learning_rates
from ..records.devices import available_device

BETA1, BETA2, EPS = 0.9, 0.999, 1e-8  # AMSGrad (torch.optim.Adam(amsgrad=True) defaults)


def twice(params: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """One agent's parameters (1, ...) as a stack of two rows, itself twice: the model is evaluated so."""
    return {k: torch.cat([v, v]) for k, v in params.items()}


def q_values(model: Model, params: dict, s: torch.Tensor) -> torch.Tensor:
    """Q(s, .) of the agent for a batch of states s (B, d): (B, actions)."""
    return model(twice(params), torch.stack([s, s]))[0]


def td_loss_and_grads(model: Model, params: dict, target: dict | None, batch, gamma: float):
    """L = mean_b (y_b - Q(s_b, a_b))^2, y = r + gamma max_a' Q_target(s', a') (1 - done), and dL/dparams, of
    the two rows (the agent twice; keep row 0). ``target`` None: C = 1, the target is the online network of
    this step, and s, s' share one forward."""
    s, a, r, s2, done = (torch.stack([x, x]) for x in batch)  # the batch of the two rows
    leaves = {k: v.detach().requires_grad_(True) for k, v in twice(params).items()}
    if target is None:
        both = model(leaves, torch.cat([s, s2], dim=1))
        q_all, q_next = both[:, : s.shape[1]], both[:, s.shape[1]:].detach()
    else:
        with torch.no_grad():
            q_next = model(twice(target), s2)
        q_all = model(leaves, s)
    y = r + gamma * q_next.max(dim=-1).values * (1 - done)
    loss = ((y - q_all.gather(-1, a[..., None]).squeeze(-1)) ** 2).mean(dim=-1)
    grads = torch.autograd.grad(loss.sum(), list(leaves.values()))
    return loss.detach(), dict(zip(leaves, grads))


class AMSGrad:
    """Adam with AMSGrad, one learning rate per parameter (of the trainable groups; the others never move)."""

    def __init__(self, params: dict[str, torch.Tensor], lrs: dict[str, float]):
        self.lrs, self.t = lrs, 0
        self.m = {k: torch.zeros_like(params[k]) for k in lrs}
        self.v = {k: torch.zeros_like(params[k]) for k in lrs}
        self.vmax = {k: torch.zeros_like(params[k]) for k in lrs}

    @torch.no_grad()
    def step(self, params: dict[str, torch.Tensor], grads: dict[str, torch.Tensor]) -> None:
        self.t += 1
        bc1 = torch.tensor([1 - BETA1 ** float(self.t)], dtype=torch.float64)
        bc2_sqrt = torch.tensor([1 - BETA2 ** float(self.t)], dtype=torch.float64).sqrt()
        for k, lr in self.lrs.items():
            p, g, shape = params[k], grads[k], (-1,) + (1,) * (params[k].dim() - 1)
            self.m[k] = self.m[k] + (g - self.m[k]) * (1 - BETA1)
            self.v[k] = self.v[k] * BETA2 + (1 - BETA2) * g * g
            self.vmax[k] = torch.maximum(self.vmax[k], self.v[k])
            step_size = (bc1.reciprocal() * lr).to(p.dtype).view(shape)
            p.copy_(p - step_size * self.m[k] / (self.vmax[k].sqrt() / bc2_sqrt.to(p.dtype).view(shape) + EPS))


class Replay:
    """FIFO replay buffer of ``capacity`` transitions (s, a, r, s', done), sampled uniformly with replacement."""

    def __init__(self, capacity: int):
        self.capacity, self.slots, self.next = capacity, [], 0

    def add(self, transition: tuple) -> None:
        if len(self.slots) < self.capacity:
            self.slots.append(transition)
        else:
            self.slots[self.next] = transition  # the oldest goes
        self.next = (self.next + 1) % self.capacity

    def sample(self, positions: np.ndarray) -> tuple[torch.Tensor, ...]:
        return tuple(torch.stack(x) for x in zip(*(self.slots[i] for i in positions)))


def grad_norms(model: Model, grads: dict[str, torch.Tensor]) -> dict[str, float]:
    """The L2 norm of the gradient of each parameter group, fixed groups included, and over all parameters
    (of row 0 of the two)."""
    sq = {k: g.flatten(1).pow(2).sum(1) for k, g in grads.items()}
    norms = {group: sum(sq[k] for k in names).sqrt() for group, names in model.groups().items()}
    norms["total"] = sum(sq.values()).sqrt()
    return {g: float(v[0]) for g, v in norms.items()}


def train_agent(config, k: int | None = None) -> dict[str, np.ndarray]:
    """Train agent ``k`` (default: ``config.first_agent``) of the ``dqn`` run ``config`` alone; its metrics,
    as study.trainers.dqn records them for one agent (arrays without the agent axis)."""
    hp, spec, k = config.dqn, env_spec(config.env), config.first_agent if k is None else k
    device = available_device(config.device)
    # Agent k draws everything from (seed, k): its initial parameters, its environment and one numpy stream
    # for exploration and replay sampling.
    seeds = seed_sequence(config.seed, k)
    init_seed, env_seed = (int(v) for v in seeds.generate_state(2))
    rng = np.random.default_rng(seeds.spawn(1)[0])
    model = Model(config.model)
    params = model.init_params([init_seed], device)
    target = {name: p.clone() for name, p in params.items()}
    opt = AMSGrad(params, param_learning_rates(model, config.lr))
    replay = Replay(hp.buffer_size)
    as_tensor = lambda x: torch.as_tensor(x, dtype=model.dtype, device=device)  # noqa: E731
    env = make_env(config.env)
    obs = preprocess(config.env, env.reset(seed=env_seed)[0], config.model.family)

    eps, training, steps, solved_at = hp.epsilon_start, True, 0, -1
    returns, lengths, epsilons = np.full(hp.episodes, np.nan), np.zeros(hp.episodes, np.int64), np.full(hp.episodes,
                                                                                                         np.nan)
    series: dict[str, list[float]] = {"loss": [], "train_env_step": []}
    for episode in range(hp.episodes):
        ep_return, ep_len, done = 0.0, 0, False
        while not done:
            # 1. act epsilon-greedily: the agent draws whether it explores every step
            with torch.no_grad():
                greedy = int(q_values(model, params, as_tensor(obs)[None]).argmax(-1)[0])
            action = int(rng.integers(spec.actions)) if rng.random() < eps else greedy
            raw, reward, terminated, truncated, _ = env.step(action)
            next_obs = preprocess(config.env, raw, config.model.family)
            steps, ep_return, ep_len, done = steps + 1, ep_return + reward, ep_len + 1, terminated or truncated
            # 2. store the transition; the time limit ends the episode as terminal unless bootstrapped through
            terminal = terminated or (truncated and not hp.bootstrap_truncation)
            replay.add((as_tensor(obs), torch.as_tensor(action, device=device), as_tensor(reward),
                        as_tensor(next_obs), as_tensor(float(terminal))))
            obs = next_obs
            # 3. update every update_every steps while training, from the first transition on
            if training and steps % hp.update_every == 0:
                batch = replay.sample(rng.integers(0, len(replay.slots), hp.batch_size))
                loss, grads = td_loss_and_grads(model, params, None if hp.target_every == 1 else target, batch,
                                                hp.gamma)
                opt.step(params, {name: g[:1] for name, g in grads.items()})
                series["loss"].append(float(loss[0]))
                for group, norm in grad_norms(model, grads).items():
                    series.setdefault(f"grad_norm_{group}", []).append(norm)
                series["train_env_step"].append(float(steps))
            # 4. copy the online network to the target every C steps
            if hp.target_every > 1 and steps % hp.target_every == 0:
                target = {name: p.clone() for name, p in params.items()}
        # 5. end the episode: record it, decay epsilon while training
        returns[episode], lengths[episode], epsilons[episode] = ep_return, ep_len, eps
        if training:
            eps = max(hp.epsilon_min, eps * hp.epsilon_decay)
            # 6. solve rule: the mean return of the last solve_window episodes reaches the threshold
            window = returns[max(0, episode + 1 - hp.solve_window): episode + 1]
            if hp.stop_when_solved and episode + 1 >= hp.solve_window and window.mean() >= spec.solve_threshold:
                training, solved_at = False, episode
        if episode + 1 < hp.episodes:
            obs = preprocess(config.env, env.reset()[0], config.model.family)
    env.close()
    return {"returns": returns, "lengths": lengths, "epsilon": epsilons, "solved_episode": np.array(solved_at),
            "agent_steps": np.array(steps), **{name: np.array(v) for name, v in series.items()}}
