"""Deep Q-learning for a stack of VQC agents trained in lockstep (SPEC S4).

A run trains ``agents`` independent agents of one configuration at once: each
has its own gymnasium environment, replay buffer, random streams, epsilon and
solve state, but all greedy actions come from one batched forward and all
updates from one batched backward. Agent k's random streams depend only on
(seed, k), so agent k inside a stack behaves as agent k trained alone
(``first_agent=k, agents=1``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from .config import ConfigError, field, require, require_device
from .envs import env_spec, make_env, preprocess
from .models import GROUPS, Model, ModelConfig
from .optim import LearningRates, StackedAMSGrad, param_learning_rates
from .runs import Metrics, Progress


# --------------------------------------------------------------------------- configs


@dataclass(frozen=True)
class DQNConfig:
    """DQN hyperparameters (SPEC S4, per-figure values in S7)."""

    episodes: int = field(1000, "episodes M every agent plays")
    batch_size: int = field(16, "transitions per update, sampled uniformly with replacement")
    update_every: int = field(1, "environment steps between updates of the online network")
    target_every: int = field(1, "environment steps C between copies online -> target")
    buffer_size: int = field(10000, "replay buffer capacity (FIFO)")
    gamma: float = field(0.99, "discount factor")
    epsilon_start: float = field(1.0, "initial exploration rate")
    epsilon_decay: float = field(0.99, "epsilon <- max(epsilon_min, epsilon * decay) after each episode")
    epsilon_min: float = field(0.01, "lower bound of epsilon")
    solve_window: int = field(100, "episodes averaged by the solve rule")
    stop_when_solved: bool = field(True, "solved agents stop training but keep acting (SPEC S4)")
    bootstrap_truncation: bool = field(False, "false: time-limit truncation is terminal (paper); true: bootstrap through it")

    def __post_init__(self):
        for key in ("episodes", "batch_size", "update_every", "target_every", "buffer_size", "solve_window"):
            value = getattr(self, key)
            require(value >= 1, f"dqn.{key}", value, "must be a positive integer")
        require(0 <= self.gamma <= 1, "dqn.gamma", self.gamma, "must lie in [0, 1]")
        require(0 <= self.epsilon_min <= self.epsilon_start <= 1, "dqn.epsilon_start", self.epsilon_start, "need 0 <= epsilon_min <= epsilon_start <= 1")
        require(0 < self.epsilon_decay <= 1, "dqn.epsilon_decay", self.epsilon_decay, "must lie in (0, 1]")


@dataclass(frozen=True)
class DQNRunConfig:
    """One configuration of a DQN figure: ``agents`` agents of one model on one environment."""

    env: str = field("CartPole-v0", "gymnasium environment id: CartPole-v0 or Acrobot-v1")
    agents: int = field(10, "independent agents trained together")
    seed: int = field(0, "base seed; agent k draws everything from (seed, k)")
    first_agent: int = field(0, "index of the first agent (to train a slice of a stack)")
    device: str = field("cpu", "torch device: cpu or cuda")
    dqn: DQNConfig = field(DQNConfig(), "DQN hyperparameters")
    model: ModelConfig = field(ModelConfig(), "the circuit model")
    lr: LearningRates = field(LearningRates(), "learning rate per parameter group")

    def __post_init__(self):
        spec = env_spec(self.env)
        require(self.agents >= 1, "agents", self.agents, "must be a positive integer")
        require(self.first_agent >= 0, "first_agent", self.first_agent, "must be >= 0")
        require(self.seed >= 0, "seed", self.seed, "must be >= 0")
        require_device("device", self.device)
        require(
            self.model.input_dim == spec.features,
            "model.input_dim",
            self.model.input_dim,
            f"{self.env} gives {spec.features} features",
        )
        require(
            self.model.n_actions == spec.actions,
            "model.observables",
            list(self.model.observables),
            f"{self.env} has {spec.actions} actions: give one observable per action",
        )


# --------------------------------------------------------------------------- loss


def td_loss(
    model: Model,
    online: dict[str, torch.Tensor],
    target: dict[str, torch.Tensor] | None,
    batch: tuple[torch.Tensor, ...],
    gamma: float,
) -> torch.Tensor:
    """Per-agent MSE between y = r + gamma max_a' Q_target(s', a') (1 - done) and Q_online(s, a): (A,).

    batch = (s (A,B,d), a (A,B) long, r (A,B), s' (A,B,d), done (A,B) float). ``target=None``
    means the target network equals the online one (C = 1): then s and s' go through a single
    forward of 2B samples, and y is detached. Agents' losses are independent, so the gradient of
    their sum is each agent's own gradient.
    """
    s, a, r, s2, done = batch
    if target is None:
        both = model(online, torch.cat([s, s2], dim=1))
        q_all, q_next = both[:, : s.shape[1]], both[:, s.shape[1] :].detach()
    else:
        with torch.no_grad():
            q_next = model(target, s2)
        q_all = model(online, s)
    y = r + gamma * q_next.max(dim=-1).values * (1 - done)
    q = q_all.gather(-1, a[..., None]).squeeze(-1)
    return ((y - q) ** 2).mean(dim=-1)


def loss_and_grads(
    model: Model,
    online: dict[str, torch.Tensor],
    target: dict[str, torch.Tensor] | None,
    batch: tuple[torch.Tensor, ...],
    gamma: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Per-agent loss (A,) and the gradient of every parameter (fixed groups included, SPEC S4)."""
    leaves = {k: v.detach().requires_grad_(True) for k, v in online.items()}
    loss = td_loss(model, leaves, target, batch, gamma)
    grads = torch.autograd.grad(loss.sum(), list(leaves.values()))
    return loss.detach(), dict(zip(leaves, grads))


def grad_norms(model: Model, grads: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Per-agent L2 norms (A,): ``total`` over all parameters, and one per group."""
    sq = {k: g.flatten(1).pow(2).sum(1) for k, g in grads.items()}
    out = {group: sum(sq[k] for k in names).sqrt() for group, names in model.groups().items()}
    out["total"] = sum(sq.values()).sqrt()
    return out


# --------------------------------------------------------------------------- replay


class StackedReplay:
    """One FIFO replay buffer per agent, stored as (A, capacity, ...) tensors."""

    def __init__(self, agents: int, capacity: int, features: int, dtype: torch.dtype, device):
        self.capacity = capacity
        self.s = torch.zeros(agents, capacity, features, dtype=dtype, device=device)
        self.s2 = torch.zeros_like(self.s)
        self.a = torch.zeros(agents, capacity, dtype=torch.long, device=device)
        self.r = torch.zeros(agents, capacity, dtype=dtype, device=device)
        self.done = torch.zeros(agents, capacity, dtype=dtype, device=device)
        self.size = np.zeros(agents, dtype=np.int64)
        self.ptr = np.zeros(agents, dtype=np.int64)

    def add(self, idx: np.ndarray, s, a, r, s2, done) -> None:
        """Store one transition for each agent in idx (tensors of leading size len(idx))."""
        rows = torch.as_tensor(idx, device=self.s.device)
        cols = torch.as_tensor(self.ptr[idx], device=self.s.device)
        self.s[rows, cols] = s
        self.a[rows, cols] = a
        self.r[rows, cols] = r
        self.s2[rows, cols] = s2
        self.done[rows, cols] = done
        self.ptr[idx] = (self.ptr[idx] + 1) % self.capacity
        self.size[idx] = np.minimum(self.size[idx] + 1, self.capacity)

    def sample(self, idx: np.ndarray, positions: np.ndarray) -> tuple[torch.Tensor, ...]:
        """The transitions at positions (len(idx), B) of the agents idx."""
        rows = torch.as_tensor(idx, device=self.s.device)[:, None]
        cols = torch.as_tensor(positions, device=self.s.device)
        return self.s[rows, cols], self.a[rows, cols], self.r[rows, cols], self.s2[rows, cols], self.done[rows, cols]


# --------------------------------------------------------------------------- trainer


class _Series:
    """Per-agent growing float arrays (training steps differ between agents)."""

    def __init__(self, agents: int):
        self.data = np.full((agents, 1024), np.nan)
        self.count = np.zeros(agents, dtype=np.int64)

    def append(self, idx: np.ndarray, values: np.ndarray) -> None:
        need = int(self.count[idx].max()) + 1 if len(idx) else 0
        if need > self.data.shape[1]:
            grown = np.full((self.data.shape[0], max(need, 2 * self.data.shape[1])), np.nan)
            grown[:, : self.data.shape[1]] = self.data
            self.data = grown
        self.data[idx, self.count[idx]] = values
        self.count[idx] += 1

    def array(self) -> np.ndarray:
        return self.data[:, : int(self.count.max(initial=0))].copy()


def agent_seeds(seed: int, agent: int) -> tuple[int, int, np.random.Generator]:
    """(parameter seed, environment seed, numpy generator) of agent k: a function of (seed, k) only."""
    ss = np.random.SeedSequence([seed, agent])
    init_seed, env_seed = (int(v) for v in ss.generate_state(2))
    return init_seed, env_seed, np.random.default_rng(ss.spawn(1)[0])


def train(config: DQNRunConfig, progress: Progress | None = None) -> Metrics:
    """Train the agents of one configuration; returns their metrics (see :func:`execute`)."""
    cfg, hp = config, config.dqn
    spec = env_spec(cfg.env)
    device = torch.device(cfg.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={cfg.device!r}: CUDA is not available on this machine")
    model = Model(cfg.model)
    A, M = cfg.agents, hp.episodes
    agents = range(cfg.first_agent, cfg.first_agent + A)
    seeds = [agent_seeds(cfg.seed, k) for k in agents]
    online = model.init_params([s[0] for s in seeds], device)
    target = {k: v.clone() for k, v in online.items()}
    opt = StackedAMSGrad(online, param_learning_rates(model, cfg.lr))
    rngs = [s[2] for s in seeds]
    envs = [make_env(cfg.env) for _ in agents]
    obs = np.stack([preprocess(cfg.env, e.reset(seed=s[1])[0], cfg.model.family) for e, s in zip(envs, seeds)])
    replay = StackedReplay(A, hp.buffer_size, spec.features, model.dtype, device)

    returns = np.full((A, M), np.nan)
    lengths = np.zeros((A, M), dtype=np.int64)
    epsilons = np.full((A, M), np.nan)  # the exploration rate each episode was played with
    solved_at = np.full(A, -1, dtype=np.int64)
    episode = np.zeros(A, dtype=np.int64)  # episodes finished
    ep_return = np.zeros(A)
    ep_len = np.zeros(A, dtype=np.int64)
    steps = np.zeros(A, dtype=np.int64)  # environment steps taken
    eps = np.full(A, hp.epsilon_start)
    training = np.ones(A, dtype=bool)
    losses, norms = _Series(A), {k: _Series(A) for k in (*GROUPS, "total")}
    train_env_step = _Series(A)
    started, last_report, total_steps = time.perf_counter(), 0.0, 0
    all_agents = torch.ones(A, dtype=torch.bool, device=device)

    while True:
        act = np.nonzero(episode < M)[0]
        if len(act) == 0:
            break
        steps[act] += 1
        total_steps += len(act)
        # Epsilon-greedy: every agent draws from its own stream, explore or not (SPEC S4).
        with torch.no_grad():
            x = torch.as_tensor(obs[act], dtype=model.dtype, device=device)[:, None, :]
            greedy = model({k: v[act] for k, v in online.items()} if len(act) < A else online, x)
            greedy = greedy[:, 0].argmax(-1).cpu().numpy()
        actions = np.empty(len(act), dtype=np.int64)
        for j, k in enumerate(act):
            explore = rngs[k].random() < eps[k]
            actions[j] = rngs[k].integers(spec.actions) if explore else greedy[j]
        raw, rewards, terms, truncs = [], np.empty(len(act)), np.empty(len(act), dtype=bool), np.empty(len(act), dtype=bool)
        for j, k in enumerate(act):
            o, rewards[j], terms[j], truncs[j], _ = envs[k].step(int(actions[j]))
            raw.append(o)
        next_obs = preprocess(cfg.env, np.stack(raw), cfg.model.family)
        # The authors' gym treated the time limit as terminal; the switch bootstraps through it.
        dones = (terms | (truncs & (not hp.bootstrap_truncation))).astype(np.float64)
        ended = terms | truncs
        tt = lambda a: torch.as_tensor(a, dtype=model.dtype, device=device)  # noqa: E731
        replay.add(act, tt(obs[act]), torch.as_tensor(actions, device=device), tt(rewards), tt(next_obs), tt(dones))
        ep_return[act] += rewards
        ep_len[act] += 1
        obs[act] = next_obs

        # One optimiser step for every agent still training whose counter hits update_every.
        upd = act[training[act] & (steps[act] % hp.update_every == 0)]
        if len(upd):
            positions = np.stack([rngs[k].integers(0, replay.size[k], hp.batch_size) for k in upd])
            batch = replay.sample(upd, positions)
            sub = lambda p: p if len(upd) == A else {k: v[upd] for k, v in p.items()}  # noqa: E731
            # With C = 1 the target copy made after every step equals the online network.
            tgt = None if hp.target_every == 1 else sub(target)
            loss, grads = loss_and_grads(model, sub(online), tgt, batch, hp.gamma)
            if len(upd) < A:
                mask = torch.zeros(A, dtype=torch.bool, device=device)
                mask[torch.as_tensor(upd, device=device)] = True
                full = {k: torch.zeros_like(v) for k, v in online.items()}
                for k in full:
                    full[k][torch.as_tensor(upd, device=device)] = grads[k]
                opt.step(online, full, mask)
            else:
                opt.step(online, grads, all_agents)
            losses.append(upd, loss.cpu().numpy())
            per_group = grad_norms(model, grads)
            values = torch.stack(list(per_group.values())).cpu().numpy()  # one device sync
            for name, value in zip(per_group, values):
                norms[name].append(upd, value)
            train_env_step.append(upd, steps[upd].astype(float))
        # Target copy every C steps of the agent's own counter.
        sync = act[steps[act] % hp.target_every == 0] if hp.target_every > 1 else act[:0]
        if len(sync):
            sel = torch.zeros(A, dtype=torch.bool, device=device)
            sel[torch.as_tensor(sync, device=device)] = True
            for k in target:
                shape = (-1,) + (1,) * (target[k].dim() - 1)
                target[k] = torch.where(sel.view(shape), online[k], target[k])

        for j in np.nonzero(ended)[0]:
            k = act[j]
            e = episode[k]
            returns[k, e], lengths[k, e], epsilons[k, e] = ep_return[k], ep_len[k], eps[k]
            episode[k] += 1
            ep_return[k], ep_len[k] = 0.0, 0
            if training[k]:
                eps[k] = max(hp.epsilon_min, eps[k] * hp.epsilon_decay)
                window = returns[k, max(0, e + 1 - hp.solve_window) : e + 1]
                if hp.stop_when_solved and e + 1 >= hp.solve_window and window.mean() >= spec.solve_threshold:
                    training[k] = False
                    solved_at[k] = e
            if episode[k] < M:
                obs[k] = preprocess(cfg.env, envs[k].reset()[0], cfg.model.family)

        now = time.perf_counter()
        if progress is not None and (now - last_report > 0.5 or not (episode < M).any()):
            last_report = now
            done_eps = int(episode.sum())
            recent = [returns[k, max(0, episode[k] - 10) : episode[k]] for k in range(A) if episode[k]]
            progress(
                done_eps,
                A * M,
                mean_return=float(np.mean(np.concatenate(recent))) if recent else float("nan"),
                agent_steps_per_s=total_steps / (now - started),
                solved=int((solved_at >= 0).sum()),
            )
    for e in envs:
        e.close()
    out: Metrics = {
        "returns": returns,
        "lengths": lengths,
        "epsilon": epsilons,
        "solved_episode": solved_at,
        "loss": losses.array(),
        "train_env_step": train_env_step.array(),
        "agent_steps": steps.copy(),
        "wall_seconds": np.array(time.perf_counter() - started),
    }
    for name, series in norms.items():
        out[f"grad_norm_{name}"] = series.array()
    return out


def execute(config: DQNRunConfig, progress: Progress | None = None) -> Metrics:
    """Run kind ``dqn``: per agent the returns and lengths (A, M), the solve episode (A,, -1 if
    never), and per training step (A, T, NaN-padded) the loss and the gradient norms
    ``grad_norm_total`` / ``grad_norm_<group>``."""
    return train(config, progress)


def work(config: DQNRunConfig) -> dict:
    """Upper bound of the work of a run: agents, episodes and environment steps."""
    spec = env_spec(config.env)
    max_steps = config.agents * config.dqn.episodes * spec.max_steps
    return {"agents": config.agents, "episodes": config.dqn.episodes, "max_agent_steps": max_steps}


_CALIBRATION: dict = {}


def _best_seconds(fn, repeats: int = 5) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.min(times))  # the least disturbed repeat: other processes only add time


def tick_seconds(config: DQNRunConfig) -> float:
    """Measured seconds of one lockstep tick: batched action, one env step per agent, the update
    amortised over update_every (a calibration of a second or two, cached per model and sizes)."""
    hp, A = config.dqn, config.agents
    key = (config.env, config.model, A, hp.batch_size, hp.update_every, config.device)
    if key not in _CALIBRATION:
        spec, device = env_spec(config.env), torch.device(config.device)
        model = Model(config.model)
        online = model.init_params(range(A), device)
        target = {k: v.clone() for k, v in online.items()}
        opt = StackedAMSGrad(online, {n: 1e-3 for n in online})
        g = torch.Generator().manual_seed(0)
        rand = lambda *shape: torch.rand(shape, generator=g, dtype=model.dtype).to(device)  # noqa: E731
        B = hp.batch_size
        batch = (rand(A, B, spec.features), torch.zeros(A, B, dtype=torch.long, device=device), rand(A, B),
                 rand(A, B, spec.features), torch.zeros(A, B, dtype=model.dtype, device=device))
        mask = torch.ones(A, dtype=torch.bool, device=device)

        def update():
            _, grads = loss_and_grads(model, online, None if hp.target_every == 1 else target, batch, hp.gamma)
            opt.step(online, grads, mask)

        def act():
            with torch.no_grad():
                model(online, batch[0][:, :1]).argmax(-1).cpu()

        env = make_env(config.env)
        env.reset(seed=0)

        def env_steps():
            for _ in range(A):
                _, _, term, trunc, _ = env.step(0)
                if term or trunc:
                    env.reset()

        _CALIBRATION[key] = _best_seconds(act) + _best_seconds(update) / hp.update_every + _best_seconds(env_steps)
    return _CALIBRATION[key]


def estimate_seconds(config: DQNRunConfig) -> float:
    """Estimated wall time: measured seconds per tick x expected ticks.

    The slowest agent sets the number of ticks; episodes are taken to last 60% of the time limit on
    average (agents that learn CartPole play long episodes, Acrobot's early episodes hit the limit),
    so read it as an order of magnitude.
    """
    spec = env_spec(config.env)
    return tick_seconds(config) * config.dqn.episodes * spec.max_steps * 0.6
