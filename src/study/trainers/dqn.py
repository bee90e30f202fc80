"""Deep Q-learning for a stack of VQC agents trained in lockstep (docs/study.md#s4).

A run trains ``agents`` independent agents of one configuration at once: each
has its own gymnasium environment, replay buffer, random streams, epsilon and
solve state, but all greedy actions come from one batched forward and all
updates from one batched backward. Agent k's random streams depend only on
(seed, k), so agent k inside a stack behaves as agent k trained alone
(``first_agent=k, agents=1``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace
from typing import Literal

import numpy as np
import torch

from ..base import calibrate
from ..base.config import field, require, require_device, seed_sequence
from ..base.errors import DivergedError
from ..numerics.circuits import fast
from ..numerics.envs import env_spec, make_stack, preprocess
from ..numerics.gradients import grad_norms, loss_and_grads, td_loss
from ..numerics.models import GROUPS, Model, ModelConfig
from ..numerics.optim import LearningRates, StackedAMSGrad, param_learning_rates
from ..records import checkpoint as checkpoints
from ..records.devices import available_device
from ..records.kinds import Metrics, Progress, RunKind
from ..records.metrics import pool_agents
from ..records.preflight import complex_bytes, graph_states
from .replay import StackedReplay

# --------------------------------------------------------------------------- configs


@dataclass(frozen=True)
class DQNConfig:
    """DQN hyperparameters (docs/study.md#s4, per-figure values in S7)."""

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
    stop_when_solved: bool = field(True, "solved agents stop training but keep acting (docs/study.md#s4)")
    bootstrap_truncation: bool = field(
        False, "false: time-limit truncation is terminal (paper); true: bootstrap through it")

    def __post_init__(self):
        for key in ("episodes", "batch_size", "update_every", "target_every", "buffer_size", "solve_window"):
            value = getattr(self, key)
            require(value >= 1, f"dqn.{key}", value, "must be a positive integer")
        require(0 <= self.gamma <= 1, "dqn.gamma", self.gamma, "must lie in [0, 1]")
        require(0 <= self.epsilon_min <= self.epsilon_start <= 1, "dqn.epsilon_start", self.epsilon_start,
                "need 0 <= epsilon_min <= epsilon_start <= 1")
        require(0 < self.epsilon_decay <= 1, "dqn.epsilon_decay", self.epsilon_decay, "must lie in (0, 1]")


@dataclass(frozen=True)
class DQNRunConfig:
    """One configuration of a DQN figure: ``agents`` agents of one model on one environment."""

    env: str = field("CartPole-v0", "gymnasium environment id, one of study.numerics.envs.ENVS")
    agents: int = field(10, "independent agents trained together")
    seed: int = field(0, "base seed; agent k draws everything from (seed, k)")
    first_agent: int = field(0, "index of the first agent (to train a slice of a stack)")
    device: str = field("cpu", "torch device: cpu or cuda; auto in a sweep picks the faster per run")
    arithmetic: Literal["exact", "fast"] = fast.arithmetic_field()
    dqn: DQNConfig = field(DQNConfig(), "DQN hyperparameters")
    model: ModelConfig = field(ModelConfig(), "the circuit model")
    lr: LearningRates = field(LearningRates(), "learning rate per parameter group")

    def __post_init__(self):
        spec = env_spec(self.env)
        require(self.agents >= 1, "agents", self.agents, "must be a positive integer")
        require(self.first_agent >= 0, "first_agent", self.first_agent, "must be >= 0")
        require(self.seed >= 0, "seed", self.seed, "must be >= 0")
        require_device("device", self.device)
        fast.require_arithmetic("arithmetic", self.arithmetic)
        if self.arithmetic == "fast":
            fast.check(self.model)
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


# --------------------------------------------------------------------------- lockstep state


class _Series:
    """Per-agent growing float arrays (training steps differ between agents)."""

    def __init__(self, agents: int):
        self.data = np.full((agents, 1024), np.nan)
        self.count = np.zeros(agents, dtype=np.int64)

    @classmethod
    def of(cls, data: np.ndarray, count: np.ndarray) -> _Series:
        """The series a checkpoint saved."""
        series = cls(len(count))
        series.data, series.count = data, count
        return series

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
    ss = seed_sequence(seed, agent)
    init_seed, env_seed = (int(v) for v in ss.generate_state(2))
    return init_seed, env_seed, np.random.default_rng(ss.spawn(1)[0])


@dataclass
class AgentSettings:
    """What may differ between the agents of one stack (a packed stack holds several configurations).

    ``agents`` lists (seed, agent index) pairs; ``gamma`` is a number or one per agent; ``lrs`` maps
    each parameter some agent trains to a learning rate, a number or one per agent (0: fixed there);
    ``entangled`` is None (the config's entanglement) or, per agent, whether its CZ ring is on.
    """

    agents: list[tuple[int, int]]
    gamma: float | np.ndarray
    target_every: np.ndarray
    lrs: dict[str, float | np.ndarray]
    entangled: np.ndarray | None = None

    @classmethod
    def of(cls, config: DQNRunConfig) -> AgentSettings:
        """The settings of one configuration: the same for all its agents."""
        ks = range(config.first_agent, config.first_agent + config.agents)
        lrs = param_learning_rates(Model(config.model), config.lr)
        return cls([(config.seed, k) for k in ks], config.dqn.gamma,
                   np.full(config.agents, config.dqn.target_every, dtype=np.int64), lrs)


@dataclass
class Lockstep:
    """Per-agent progress of a stack: everything a tick reads and writes besides networks and buffers."""

    obs: np.ndarray  # preprocessed current observation (A, d)
    eps: np.ndarray  # exploration rate of the running episode
    returns: np.ndarray  # (A, M), NaN until played
    lengths: np.ndarray
    epsilons: np.ndarray  # the exploration rate each episode was played with
    solved_at: np.ndarray  # episode of the solve, -1 if none
    training: np.ndarray  # False once solved (docs/study.md#s4)
    episode: np.ndarray  # episodes finished
    ep_return: np.ndarray
    ep_len: np.ndarray
    steps: np.ndarray  # environment steps taken
    series: dict[str, _Series]  # per training step: loss, grad_norm_<group|total>, train_env_step
    total_steps: int = 0
    seconds: float = 0.0  # wall time of earlier sessions of this run (resumed from a checkpoint)

    def record(self, agents: np.ndarray, values: dict[str, np.ndarray]) -> None:
        """One training step's loss and gradient norms of ``agents``, at their environment step."""
        for name, value in values.items():
            self.series[name].append(agents, value)
        self.series["train_env_step"].append(agents, self.steps[agents].astype(float))

    def end_episodes(self, agents: np.ndarray, hp: DQNConfig, solve_threshold: float) -> list[int]:
        """Record the episodes ``agents`` just finished, decay their epsilon, apply the solve rule
        (docs/study.md#s4); returns the agents with episodes left to play."""
        going_on = []
        for k in agents:
            e = self.episode[k]
            self.returns[k, e], self.lengths[k, e], self.epsilons[k, e] = self.ep_return[k], self.ep_len[k], self.eps[k]
            self.episode[k] += 1
            self.ep_return[k], self.ep_len[k] = 0.0, 0
            if self.training[k]:
                self.eps[k] = max(hp.epsilon_min, self.eps[k] * hp.epsilon_decay)
                window = self.returns[k, max(0, e + 1 - hp.solve_window) : e + 1]
                if hp.stop_when_solved and e + 1 >= hp.solve_window and window.mean() >= solve_threshold:
                    self.training[k] = False
                    self.solved_at[k] = e
            if self.episode[k] < hp.episodes:
                going_on.append(k)
        return going_on

    def as_dict(self) -> dict:
        """Every field as plain data (arrays and numbers), what a checkpoint saves."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        return {**out, "series": {n: {"data": s.data, "count": s.count} for n, s in self.series.items()}}

    @classmethod
    def of(cls, plain: dict) -> Lockstep:
        """The state :meth:`as_dict` saved."""
        return cls(**{**plain, "series": {n: _Series.of(**s) for n, s in plain["series"].items()}})

    @classmethod
    def new(cls, obs: np.ndarray, episodes: int, epsilon: float) -> Lockstep:
        A, M = obs.shape[0], episodes
        names = ("loss", *(f"grad_norm_{g}" for g in (*GROUPS, "total")), "train_env_step")
        counts = lambda: np.zeros(A, dtype=np.int64)  # noqa: E731
        return cls(obs=obs, eps=np.full(A, epsilon), returns=np.full((A, M), np.nan),
                   lengths=np.zeros((A, M), dtype=np.int64), epsilons=np.full((A, M), np.nan),
                   solved_at=np.full(A, -1, dtype=np.int64), training=np.ones(A, dtype=bool), episode=counts(),
                   ep_return=np.zeros(A), ep_len=counts(), steps=counts(), series={n: _Series(A) for n in names})


# --------------------------------------------------------------------------- trainer

STATE_FORMAT = 2  # of Stack.checkpoint_state; bump when its layout changes (older checkpoints are refused)


class Stack:
    """A lockstep stack of agents: networks, optimiser, replay, environments, streams and progress.

    One :meth:`tick` is the trainer's phases, in order: act, step environments, update, sync
    target, end episodes. :meth:`checkpoint_state` and :meth:`restore` save and load all it holds.
    """

    def __init__(self, config: DQNRunConfig, settings: AgentSettings | None = None):
        self.cfg, self.hp, self.spec = config, config.dqn, env_spec(config.env)
        self.device = available_device(config.device)
        self.settings = settings = settings or AgentSettings.of(config)
        self.model = Model(config.model, settings.entangled, config.arithmetic)
        seeds = [agent_seeds(s, k) for s, k in settings.agents]
        self.A = len(seeds)
        self.online = self.model.init_params([s[0] for s in seeds], self.device)
        self.target = {k: v.clone() for k, v in self.online.items()}
        self.opt = StackedAMSGrad(self.online, {k: _per_agent(v, self.device) for k, v in settings.lrs.items()})
        self.gamma = _per_agent(settings.gamma, self.device, self.model.dtype, column=True)
        # C = 1 agents read the online net as target (one forward of s and s'); the choice is per agent, so
        # that an agent computes the same whatever the C of the agents beside it (docs/study.md#s4-layout).
        self.merged = settings.target_every == 1
        self.uses_target = bool((~self.merged).any())
        self.rngs = [s[2] for s in seeds]
        self.envs = make_stack(config.env, [s[1] for s in seeds])  # every agent's environment, stepped as arrays
        obs = self._features(self.envs.first_obs())
        self.replay = StackedReplay(self.A, self.hp.buffer_size, self.spec.features, self.model.dtype, self.device)
        self.state = Lockstep.new(obs, self.hp.episodes, self.hp.epsilon_start)
        self.shared: _Shared | None = None  # the online layer matrices of the running tick (act, then update)
        self.started = time.perf_counter()

    def _features(self, raw) -> np.ndarray:
        return preprocess(self.cfg.env, raw, self.cfg.model.family)

    def _tensor(self, a) -> torch.Tensor:
        return torch.as_tensor(a, dtype=self.model.dtype, device=self.device)

    def active(self) -> np.ndarray:
        """Agents with episodes left to play."""
        return np.nonzero(self.state.episode < self.hp.episodes)[0]

    def tick(self, act: np.ndarray) -> None:
        """One lockstep step of the agents ``act``: every phase, in order."""
        ended = self.step_envs(act, self.act(act))
        self.update(act)
        self.shared = None
        self.sync_target(act)
        self.end_episodes(act, ended)

    def act(self, act: np.ndarray) -> np.ndarray:
        """Epsilon-greedy: every agent draws from its own stream, explore or not (docs/study.md#s4)."""
        rows = solo_padded(act)
        model, params = self.model.rows(rows), _rows(self.online, rows, self.A)
        self.shared = self._share(act, rows, model, params)
        params, layers = (params, None) if self.shared is None else (self.shared.leaves, self.shared.layers)
        with torch.no_grad():
            x = self._tensor(self.state.obs[rows])[:, None, :]
            greedy = model(params, x, layers)[: len(act), 0].argmax(-1).cpu().numpy()
        return _epsilon_greedy([self.rngs[k] for k in act], self.state.eps[act], greedy, self.spec.actions)

    def _share(self, act: np.ndarray, rows: np.ndarray, model: Model, params: dict) -> _Shared | None:
        """When an agent of ``act`` updates in this tick: the online parameters of ``rows`` as autograd leaves and
        the model's layer matrices of them, computed once for the action forward and the update (the same
        operations on the same values as each computing its own: the same bits)."""
        st = self.state
        if not (st.training[act] & ((st.steps[act] + 1) % self.hp.update_every == 0)).any():
            return None  # step_envs counts this step: update() then trains those whose counter hits update_every
        with torch.enable_grad():
            leaves = {k: v.detach().requires_grad_(True) for k, v in params.items()}
            layers = model.layers(leaves)
        return None if layers is None else _Shared(rows, leaves, layers)

    def step_envs(self, act: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """One environment step per acting agent, stored in its replay buffer; returns which episodes ended."""
        st, n = self.state, len(act)
        st.steps[act] += 1
        st.total_steps += n
        raw, rewards, terms, truncs = self.envs.step(act, actions)
        next_obs = self._features(raw)
        # The authors' gym treated the time limit as terminal; the switch bootstraps through it.
        dones = (terms | (truncs & (not self.hp.bootstrap_truncation))).astype(np.float64)
        self.replay.add(act, self._tensor(st.obs[act]), torch.as_tensor(actions, device=self.device),
                        self._tensor(rewards), self._tensor(next_obs), self._tensor(dones))
        st.ep_return[act] += rewards
        st.ep_len[act] += 1
        st.obs[act] = next_obs
        return terms | truncs

    def update(self, act: np.ndarray) -> None:
        """One optimiser step for every agent still training whose counter hits update_every."""
        st = self.state
        upd = act[st.training[act] & (st.steps[act] % self.hp.update_every == 0)]
        if not len(upd):
            return
        positions = {k: self.rngs[k].integers(0, self.replay.size[k], self.hp.batch_size) for k in upd}
        merged = self.merged[upd]
        order = np.concatenate([np.nonzero(merged)[0], np.nonzero(~merged)[0]])
        parts = [self._gradients(group, np.stack([positions[k] for k in group]), m)
                 for group, m in ((upd[merged], True), (upd[~merged], False)) if len(group)]
        back = torch.as_tensor(np.argsort(order), device=self.device)  # the groups' rows back in upd order
        grads = {k: torch.cat([p[0][k] for p in parts])[back] for k in self.online}
        values = torch.cat([p[1] for p in parts], dim=1)[:, back].cpu().numpy()  # one device sync
        rows = torch.as_tensor(upd, device=self.device)
        mask = torch.zeros(self.A, dtype=torch.bool, device=self.device)
        mask[rows] = True
        self.opt.step(self.online, grads if len(upd) == self.A else _scatter(grads, rows, self.online), mask)
        per_group = ("loss", *(f"grad_norm_{g}" for g in self.model.groups()), "grad_norm_total")
        _stop_if_diverged(values, upd, st.steps)
        st.record(upd, dict(zip(per_group, values, strict=True)))

    def _gradients(self, idx: np.ndarray, positions: np.ndarray, merged: bool) -> tuple[dict, torch.Tensor]:
        """Gradients (len(idx), ...) of agents idx and their loss and gradient norms (1 + groups + 1, len(idx));
        ``merged``: C = 1 agents (one forward of s and s'). A lone agent is computed twice over, as a stack of
        two: torch picks other kernels for one matrix than for a batch (docs/study.md#s4-layout)."""
        n, rows = len(idx), solo_padded(idx)
        batch = self.replay.sample(rows, np.concatenate([positions, positions]) if n == 1 else positions)
        target = None if merged else _rows(self.target, rows, self.A)
        gamma = self.gamma if np.ndim(self.settings.gamma) == 0 else self.gamma[torch.as_tensor(rows)]
        model = self.model.rows(rows)
        shared = None if self.shared is None else self.shared.at(rows)
        if shared is None:
            loss, grads = loss_and_grads(model, _rows(self.online, rows, self.A), target, batch, gamma)
        else:  # through the layer matrices of act(); another group may go through them after this one
            params, layers, pos = shared
            loss = td_loss(model, params, target, batch, gamma, layers)
            leaves = self.shared.leaves
            grads = torch.autograd.grad(loss.sum(), list(leaves.values()), retain_graph=True)
            grads = {k: g if pos is None else g[pos] for k, g in zip(leaves, grads, strict=True)}
            loss = loss.detach()
        values = torch.stack([loss, *grad_norms(model, grads).values()])
        return {k: g[:n] for k, g in grads.items()}, values[:, :n]

    def sync_target(self, act: np.ndarray) -> None:
        """Target copy every C steps of the agent's own counter."""
        sync = act[self.state.steps[act] % self.settings.target_every[act] == 0] if self.uses_target else act[:0]
        if len(sync):
            self.target = _copy_rows(self.online, self.target, sync)

    def end_episodes(self, act: np.ndarray, ended: np.ndarray) -> None:
        """Record finished episodes (:meth:`Lockstep.end_episodes`), reset the environments of those that go on."""
        for k in self.state.end_episodes(act[ended], self.hp, self.spec.solve_threshold):
            self.state.obs[k] = self._features(self.envs.reset(k))

    def seconds(self) -> float:
        """Wall time of this run so far, earlier sessions included."""
        return self.state.seconds + time.perf_counter() - self.started

    def checkpoint_state(self) -> dict:
        """Everything a tick reads or writes (study.records.checkpoint adds the process's random streams)."""
        rb, opt = self.replay, self.opt
        return {"format": STATE_FORMAT, "agents": list(self.settings.agents), "seconds": self.seconds(),
                "online": self.online, "target": self.target, "opt_steps": opt.steps, "opt_state": opt.state,
                "replay": rb.state_dict(),
                "rngs": [g.bit_generator.state for g in self.rngs], "envs": self.envs.agent_states(),
                "state": self.state.as_dict()}

    def restore(self, blob: dict) -> None:
        """Put a :meth:`checkpoint_state` of the same run back into this freshly built stack."""
        if blob.get("format") != STATE_FORMAT or blob["agents"] != list(self.settings.agents):
            raise ValueError("checkpoint belongs to another run or format")
        move = lambda d: {k: v.to(self.device) for k, v in d.items()}  # noqa: E731
        self.online.update(move(blob["online"]))  # in place: the optimiser holds this dict
        self.target = move(blob["target"])
        self.opt.steps = blob["opt_steps"].to(self.device)
        self.opt.state = {k: move(v) for k, v in blob["opt_state"].items()}
        self.replay.load_state_dict(blob["replay"])
        for g, s in zip(self.rngs, blob["rngs"], strict=True):
            g.bit_generator.state = s
        self.envs.load_agent_states(blob["envs"])
        self.state = Lockstep.of(blob["state"])
        self.state.seconds, self.started = blob["seconds"], time.perf_counter()


@dataclass
class _Shared:
    """The online parameters of the rows ``rows`` of one tick as autograd leaves, and their layer matrices."""

    rows: np.ndarray
    leaves: dict[str, torch.Tensor]
    layers: dict[str, torch.Tensor]

    def at(self, rows: np.ndarray) -> tuple[dict, dict, torch.Tensor | None] | None:
        """Parameters, layer matrices and their positions among ``self.rows`` (None: all, in order) of ``rows``;
        None where a lone agent among several is computed twice over (its two rows would add their gradients)."""
        if len(rows) == len(self.rows) and (rows == self.rows).all():
            return self.leaves, self.layers, None
        if len(rows) == 2 and rows[0] == rows[1]:
            return None
        pos = torch.as_tensor(np.searchsorted(self.rows, rows), device=next(iter(self.leaves.values())).device)
        return {k: v[pos] for k, v in self.leaves.items()}, {k: v[pos] for k, v in self.layers.items()}, pos


def _per_agent(value, device, dtype=torch.float64, column: bool = False):
    """A number stays a number (the single-configuration arithmetic); an array becomes (A,) or (A, 1)."""
    if np.ndim(value) == 0:
        return value
    t = torch.as_tensor(np.asarray(value, dtype=np.float64), dtype=dtype, device=device)
    return t[:, None] if column else t


def _rows(params: dict[str, torch.Tensor], idx: np.ndarray, agents: int) -> dict[str, torch.Tensor]:
    """The parameters of agents ``idx`` (all of them, in order: as they are)."""
    return params if every_agent(idx, agents) else {k: v[idx] for k, v in params.items()}


class Reporter:
    """Progress of a stack (episodes done, recent mean return, speed, and the episodes done at the checkpoint it
    resumed from, if any), at most every half second and at the end."""

    def __init__(self, progress: Progress | None):
        self.progress, self.last, self.resumed_at = progress, 0.0, None

    def __call__(self, stack: Stack) -> None:
        st, hp, now = stack.state, stack.hp, time.perf_counter()
        finished = not (st.episode < hp.episodes).any()
        if self.progress is None or (now - self.last <= 0.5 and not finished):
            return
        self.last = now
        recent = [st.returns[k, max(0, st.episode[k] - 10) : st.episode[k]] for k in range(stack.A) if st.episode[k]]
        self.progress(int(st.episode.sum()), stack.A * hp.episodes,
                      mean_return=float(np.mean(np.concatenate(recent))) if recent else float("nan"),
                      agent_steps_per_s=st.total_steps / (stack.seconds() or 1e-9),
                      solved=int((st.solved_at >= 0).sum()),
                      **({} if self.resumed_at is None else {"resumed_at_episode": self.resumed_at}))


def every_agent(idx: np.ndarray, agents: int) -> bool:
    """Whether idx lists all ``agents`` agents of a stack, in order."""
    return len(idx) == agents and bool((np.asarray(idx) == np.arange(agents)).all())


def solo_padded(idx: np.ndarray) -> np.ndarray:
    """The rows of agents idx as the trainer computes them: a lone agent twice, else idx."""
    return np.repeat(idx, 2) if len(idx) == 1 else idx


def _epsilon_greedy(rngs: list, eps: np.ndarray, greedy: np.ndarray, actions: int) -> np.ndarray:
    """One action per agent: each draws from its own stream whether to explore, then (if so) the action."""
    out = np.empty(len(rngs), dtype=np.int64)
    for j, rng in enumerate(rngs):
        out[j] = rng.integers(actions) if rng.random() < eps[j] else greedy[j]
    return out


def _stop_if_diverged(values: np.ndarray, upd: np.ndarray, steps: np.ndarray) -> None:
    """Raise DivergedError at the first agent of ``upd`` whose loss or gradient norms (rows of ``values``) are
    not finite: a run stops rather than store NaN results."""
    if not np.isfinite(values).all():
        j = int(np.nonzero(~np.isfinite(values).all(0))[0][0])
        raise DivergedError(int(steps[upd[j]]), f"agent {int(upd[j])}: loss {values[0, j]:.3g}, "
                            f"gradient norm {values[-1, j]:.3g}", agent=int(upd[j]))


def _copy_rows(src: dict[str, torch.Tensor], dst: dict[str, torch.Tensor], rows: np.ndarray) -> dict:
    """``dst`` with the agents ``rows`` replaced by theirs in ``src`` (the target copy of those agents)."""
    device = next(iter(src.values())).device
    sel = torch.zeros(len(next(iter(src.values()))), dtype=torch.bool, device=device)
    sel[torch.as_tensor(rows, device=device)] = True
    return {k: torch.where(sel.view((-1,) + (1,) * (v.dim() - 1)), src[k], v) for k, v in dst.items()}


def _scatter(grads: dict[str, torch.Tensor], rows: torch.Tensor, like: dict[str, torch.Tensor]) -> dict:
    """Gradients of the agents ``rows`` placed in zero (A, ...) tensors shaped like ``like``."""
    full = {k: torch.zeros_like(v) for k, v in like.items()}
    for k in full:
        full[k][rows] = grads[k]
    return full


def stack_metrics(stack: Stack) -> Metrics:
    """The run's metrics (see :func:`execute`); closes the environments."""
    stack.envs.close()
    st = stack.state
    out: Metrics = {"returns": st.returns, "lengths": st.lengths, "epsilon": st.epsilons,
                    "solved_episode": st.solved_at, "loss": st.series["loss"].array(),
                    "train_env_step": st.series["train_env_step"].array(), "agent_steps": st.steps.copy(),
                    "wall_seconds": np.array(stack.seconds())}
    out.update({n: s.array() for n, s in st.series.items() if n.startswith("grad_norm_")})
    return out


def train(config: DQNRunConfig, progress: Progress | None = None, checkpoint=None,
          settings: AgentSettings | None = None) -> Metrics:
    """Train the agents of one configuration; returns their metrics (see :func:`execute`).

    ``checkpoint`` (default: the one of the run being executed, see :mod:`study.records.checkpoint`)
    resumes the run from its last checkpoint and writes a new one every few minutes.
    """
    stack, report = Stack(config, settings), Reporter(progress)
    saver = checkpoint if checkpoint is not None else checkpoints.current()
    if saver is not None and saver.resume(stack):
        report.resumed_at = int(stack.state.episode.sum())  # the bar says the run went on from a checkpoint
    while len(act := stack.active()):
        stack.tick(act)
        report(stack)
        if saver is not None:
            saver.tick(stack)
    return stack_metrics(stack)


def execute(config: DQNRunConfig, progress: Progress | None = None) -> Metrics:
    """Run kind ``dqn``: per agent the returns and lengths (A, M), the solve episode (A,, -1 if
    never), and per training step (A, T, NaN-padded) the loss and the gradient norms
    ``grad_norm_total`` / ``grad_norm_<group>``."""
    return train(config, progress)


def check_state(config: DQNRunConfig, blob) -> None:
    """Raise ValueError unless a checkpoint is of this run's agents and episodes (``study store check``)."""
    agents = [(config.seed, k) for k in range(config.first_agent, config.first_agent + config.agents)]
    checkpoints.check_stack_blob(blob, agents, config.dqn.episodes)


def work(config: DQNRunConfig) -> dict:
    """Upper bound of the work of a run: agents, episodes and environment steps."""
    spec = env_spec(config.env)
    max_steps = config.agents * config.dqn.episodes * spec.max_steps
    return {"agents": config.agents, "episodes": config.dqn.episodes, "max_agent_steps": max_steps}


def tick_seconds(config: DQNRunConfig) -> float:
    """Measured seconds of one lockstep tick of this configuration: the trainer's own phases, timed
    over a few ticks of a fresh stack (cached per process and sizes, see :mod:`study.base.calibrate`)."""
    hp = config.dqn
    key = ("dqn", config.env, config.model, config.agents, hp.batch_size, hp.update_every,
           hp.target_every > 1, config.device, config.arithmetic)
    return calibrate.cached(key, lambda: _time_ticks(config)).best


def _time_ticks(config: DQNRunConfig) -> calibrate.Timing:
    # 1000 episodes outlast the timed ticks whatever the run's count, and keep the per-episode arrays small
    stack = Stack(replace(config, dqn=replace(config.dqn, episodes=1000)))
    block = 4 * config.dqn.update_every

    def ticks():
        for _ in range(block):
            stack.tick(stack.active())

    timing = calibrate.time_call(ticks, repeats=5, warmup=1)
    return calibrate.Timing(timing.best / block, timing.median / block)


def estimate_seconds(config: DQNRunConfig) -> calibrate.Estimate:
    """Estimated wall time: measured seconds per tick x expected ticks.

    The slowest agent sets the number of ticks; its episodes are taken to last the environment's
    ``episode_fraction`` of the time limit (the mean over the reference runs' stacks), the main uncertainty
    of the band.
    """
    spec = env_spec(config.env)
    return calibrate.Estimate(tick_seconds(config) * config.dqn.episodes * spec.max_steps * spec.episode_fraction)


SERIES = len(GROUPS) + 3  # per training step: loss, train_env_step, a gradient norm per group and in total


def memory_bytes(config: DQNRunConfig) -> dict[str, int]:
    """Bytes of every array of a run that grows with its size: state vectors (with their autograd graph), batch,
    replay buffer, the (agents, episodes) records and the per-training-step series of :class:`Lockstep`.
    Integers, so that a state vector of a thousand qubits is a number and not an overflow."""
    m, hp = config.model, config.dqn
    c, dim, A, B = complex_bytes(m.precision), 2 ** m.n_qubits, config.agents, hp.batch_size
    row = (2 * m.input_dim + 2) * c // 2 + 8  # s, s', r, done in real precision, a as int64
    # At most every episode at the time limit; a growing series doubles its capacity (_Series.append).
    steps = hp.episodes * env_spec(config.env).max_steps // hp.update_every
    return {"state vectors": A * (B * (graph_states(m.n_layers) + 2) + 1) * dim * c,
            "batch": A * B * row, "replay buffer": A * hp.buffer_size * row,
            "per-episode arrays": A * hp.episodes * 3 * 8,  # returns, lengths, epsilons
            "per-step arrays": A * steps * (2 * SERIES + 1) * 8}  # + the old copy of one series while it grows


SERIES_CLOCK = "train_env_step"  # never NaN where an agent trained: gives each agent's series length


def is_series(name: str) -> bool:
    """Metrics with one column per training step (NaN-padded per agent)."""
    return name in ("loss", SERIES_CLOCK) or name.startswith("grad_norm_")


class DQNKind(RunKind):
    """Run kind ``dqn``: packed with runs of its circuit structure (``dqn_pack``) when small, split into
    agent slices (``dqn_shard``; agent k draws from (seed, k) whatever the slice) when big."""

    config = DQNRunConfig
    pack_kind, shard_kind = "dqn_pack", "dqn_shard"

    def execute(self, config: DQNRunConfig, progress: Progress | None = None) -> Metrics:
        return execute(config, progress)

    def work(self, config: DQNRunConfig) -> dict:
        return work(config)

    def estimate_seconds(self, config: DQNRunConfig) -> calibrate.Estimate:
        return estimate_seconds(config)

    def memory_bytes(self, config: DQNRunConfig) -> dict[str, int]:
        return memory_bytes(config)


class DQNShardKind(DQNKind):
    """Run kind ``dqn_shard``: a slice of the agents of a ``dqn`` run (study.pipeline.scheduling)."""

    pack_kind = shard_kind = None

    def slice(self, config: DQNRunConfig, first: int, agents: int) -> DQNRunConfig:
        return replace(config, first_agent=config.first_agent + first, agents=agents)

    def merge(self, parts: list[Metrics]) -> Metrics:
        return pool_agents(parts)


DQN, DQN_SHARD = DQNKind(), DQNShardKind()
