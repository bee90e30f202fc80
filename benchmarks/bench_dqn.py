"""Whole DQN loop: agent-steps per second of study's trainer vs the same loop on PennyLane.

One agent-step = epsilon-greedy action + environment step + store + the update when scheduled
(docs/study.md#s4). study trains the Fig. 3 configurations (from params/scaling_ablation.yaml):
one configuration of A = 10 agents in lockstep, and the packed Fig. 3 CartPole sweep (the four
re-uploading scaling variants as one stack of 40 agents, study.trainers.packing; and with 20 agents
each, a stack of 80, as a larger sweep packs). PennyLane runs the same
loop for one agent with default.qubit (torch, backprop), which is what independent PennyLane
agents cost per agent, however many there are. Both loops start from scratch, so the episodes
are the short early ones of training, where updates dominate. The packed loops run in both arithmetics
(``arithmetic: exact``, the reference bits, and ``fast``, docs/performance.md#the-fast-arithmetic), interleaved
in one process, so that their ratio is measured under the same load; so is the qubit-scaling study's 12-qubit
CartPole run (10 agents, C = 1), cut to its first episodes.
"""
from __future__ import annotations

import random
import time
from collections import deque
from dataclasses import replace

import numpy as np
import torch

from study.base.paths import project_root
from study.numerics.circuits.fast import ARITHMETICS
from study.numerics.envs import env_spec, make_env, preprocess
from study.numerics.models import build_model
from study.pennylane_ref import qnode
from study.pipeline.sweep import load_sweep
from study.trainers import packing
from study.trainers.dqn import DQNRunConfig, train
from study.validate import FIG3_PARAMS, fig3_config

EPISODES = {"CartPole-v0": 12, "Acrobot-v1": 2}  # per timed study run
PENNYLANE_STEPS = {"CartPole-v0": 150, "Acrobot-v1": 400}
# Of the 12-qubit CartPole slice: the early, short episodes, where every step also trains (no PennyLane peer: one of
# its steps takes a second).
QUBIT_SCALING_EPISODES = 3


def config(env: str, agents: int, episodes: int) -> DQNRunConfig:
    return fig3_config(env, episodes=episodes, agents=agents)


def study_rate(env: str, agents: int = 10) -> float:
    """Agent-steps per second of study.trainers.dqn.train for the Fig. 3 configuration."""
    train(config(env, agents, 1))  # warm-up (first calls allocate and fill caches)
    t0 = time.perf_counter()
    m = train(config(env, agents, EPISODES[env]))
    return float(m["agent_steps"].sum()) / (time.perf_counter() - t0)


def fig3_cartpole_pack(episodes: int, agents: int | None = None, arithmetic: str = "exact") -> packing.PackConfig:
    """The Fig. 3 CartPole sweep's re-uploading configurations (input/output scaling on/off) as one pack, with
    ``agents`` agents each (None: the sweep's 10), in ``arithmetic``."""
    sweep = load_sweep(project_root() / FIG3_PARAMS, "paper")
    members = [replace(r.config, dqn=replace(r.config.dqn, episodes=episodes), agents=agents or r.config.agents,
                       arithmetic=arithmetic)
               for r in sweep.runs if r.config.env == "CartPole-v0" and r.config.model.family == "skolik_reuploading"]
    return packing.PackConfig(tuple(members))


def packed_rate(episodes: int = EPISODES["CartPole-v0"], agents: int | None = None,
                arithmetic: str = "exact") -> tuple[float, int]:
    """Agent-steps per second of the packed Fig. 3 CartPole sweep (``agents`` per configuration), and its number
    of agents."""
    pack = fig3_cartpole_pack(episodes, agents, arithmetic)
    packing.execute(fig3_cartpole_pack(1, agents, arithmetic))  # warm-up at the same stack size
    t0 = time.perf_counter()
    m = packing.execute(pack)
    return float(m["agent_steps"].sum()) / (time.perf_counter() - t0), pack.agents


def qubit_scaling_slice(episodes: int = QUBIT_SCALING_EPISODES, arithmetic: str = "exact") -> DQNRunConfig:
    """The 12-qubit CartPole run of params/qubit_scaling.yaml (paper profile; C = 1), cut to ``episodes``."""
    sweep = load_sweep(project_root() / "params" / "qubit_scaling.yaml", "paper", only=["qubits=12"])
    (spec,) = [s for s in sweep.runs if s.config.env == "CartPole-v0"]
    return replace(spec.config, dqn=replace(spec.config.dqn, episodes=episodes), arithmetic=arithmetic)


def qubit_scaling_rate(config: DQNRunConfig) -> float:
    """Agent-steps per second of a qubit-scaling slice (after a one-episode warm-up)."""
    train(replace(config, dqn=replace(config.dqn, episodes=1)))
    t0 = time.perf_counter()
    metrics = train(config)
    return float(metrics["agent_steps"].sum()) / (time.perf_counter() - t0)


def pennylane_rate(env: str, steps: int) -> float:
    """Agent-steps per second of one agent running the same DQN loop on PennyLane default.qubit."""
    cfg = config(env, 1, 1)
    hp, spec = cfg.dqn, env_spec(env)
    model = build_model(cfg.model)
    m = cfg.model
    circuit = qnode(m.family, m.n_qubits, m.n_layers, m.entanglement, tuple(m.observables), m.encoding)
    init = model.init_params([0])
    online = {k: v[0].clone().requires_grad_(True) for k, v in init.items()}
    target = {k: v.detach().clone() for k, v in online.items()}
    lr = {"variational": 1e-3, "input_scaling": 1e-3, "output_scaling": 0.1}
    opt = torch.optim.Adam(
        [{"params": [online[n] for n in model.groups()[g]], "lr": lr[g]} for g in model.trainable_groups()],
        amsgrad=True,
    )

    def q(p, s):
        e = torch.stack(circuit(p, s), dim=-1)
        return p["w_out"] * ((e + 1) / 2 if cfg.model.rescaling == "skolik" else e)

    envi, rng, buffer = make_env(env), random.Random(0), deque(maxlen=hp.buffer_size)
    obs = preprocess(env, envi.reset(seed=0)[0], cfg.model.family)
    eps = 1.0
    t0 = time.perf_counter()
    for t in range(1, steps + 1):
        with torch.no_grad():
            greedy = int(q(online, torch.tensor(obs, dtype=torch.float32)).argmax())
        action = rng.randrange(spec.actions) if rng.random() < eps else greedy
        o, r, term, trunc, _ = envi.step(action)
        nxt = preprocess(env, o, cfg.model.family)
        buffer.append((obs, action, r, nxt, float(term or trunc)))
        obs = nxt
        if t % hp.update_every == 0:
            batch = [buffer[rng.randrange(len(buffer))] for _ in range(hp.batch_size)]
            s, a, rew, s2, d = (torch.tensor(np.array(x), dtype=torch.float32) for x in zip(*batch))
            with torch.no_grad():
                y = rew + hp.gamma * q(target, s2).max(-1).values * (1 - d)
            loss = ((y - q(online, s).gather(-1, a.long()[:, None]).squeeze(-1)) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        if t % hp.target_every == 0:
            target = {k: v.detach().clone() for k, v in online.items()}
        if term or trunc:
            eps = max(hp.epsilon_min, eps * hp.epsilon_decay)
            obs = preprocess(env, envi.reset()[0], cfg.model.family)
    return steps / (time.perf_counter() - t0)


def run(repeats: int = 3) -> dict:
    """Medians over ``repeats`` interleaved measurements of each side (the machine's speed drifts)."""
    rows = []
    for env in EPISODES:
        ours_runs, theirs_runs = [], []
        packed_runs: dict[tuple[int, str], list[float]] = {(a, ar): [] for a in (10, 20) for ar in ARITHMETICS}
        for _ in range(repeats):
            ours_runs.append(study_rate(env))
            theirs_runs.append(pennylane_rate(env, PENNYLANE_STEPS[env]))
            if env == "CartPole-v0":
                for (per_member, arithmetic), runs in packed_runs.items():
                    runs.append(packed_rate(agents=per_member, arithmetic=arithmetic)[0])
        ours, theirs = float(np.median(ours_runs)), float(np.median(theirs_runs))
        rows.append(
            dict(env=env, agents=10, study_agent_steps_per_s=round(ours, 1),
                 pennylane_agent_steps_per_s=round(theirs, 2), speedup=round(ours / theirs, 1))
        )
        if env == "CartPole-v0":  # interleaved as the packed loops
            slices = {a: qubit_scaling_slice(arithmetic=a) for a in ARITHMETICS}
            rates = [{a: qubit_scaling_rate(c) for a, c in slices.items()} for _ in range(repeats)]
            rows += [dict(env=f"{env} qubit_scaling n=12 (C = 1), {QUBIT_SCALING_EPISODES} episodes, {a}",
                          agents=c.agents, study_agent_steps_per_s=round(float(np.median([r[a] for r in rates])), 1))
                     for a, c in slices.items()]
        for (per_member, arithmetic), runs in packed_runs.items():
            if runs:
                packed = float(np.median(runs))
                rows.append(dict(env=f"{env} Fig. 3 sweep packed, {arithmetic}",
                                 agents=fig3_cartpole_pack(1, per_member).agents,
                                 study_agent_steps_per_s=round(packed, 1),
                                 pennylane_agent_steps_per_s=round(theirs, 2), speedup=round(packed / theirs, 1)))
    return {"unit": "agent-steps per second (action + env step + store + scheduled update)", "rows": rows}
