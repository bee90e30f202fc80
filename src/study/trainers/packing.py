"""Packing: DQN configurations that share a circuit structure train as one lockstep stack.

Small (4-qubit) runs are overhead-bound: a stack of 40 agents costs about a third per agent of a
stack of 10. A pack stacks the agents of several configurations of one sweep whose circuit
structure is equal (family, n, L, entanglement, observables, rescaling, environment, every DQN
setting but gamma and C, device); what may differ goes into per-agent settings (which groups
train, target period C, learning rates, gamma, seed, agent index, and entanglement where the
family's fast path can switch the CZ ring per agent: UQC up to study.numerics.simulator.DENSE_MAX qubits).
Each member's metrics are then split back and stored under its own hash, as if it had run alone:
agent k of a member draws from (seed, k) exactly as alone, and only the batched arithmetic around
it changes shape (equal in complex128 to rounding, see tests/trainers/test_dqn_packing.py).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from ..base.config import field, require, to_dict
from ..numerics import circuits
from ..numerics.optim import param_learning_rates
from ..records.checkpoint import check_stack_blob
from ..records.identity import canonical_json
from ..records.kinds import Metrics, Progress, RunKind
from . import dqn
from .dqn import SERIES_CLOCK, AgentSettings, DQNRunConfig, Model, is_series, train

PER_AGENT = ("seed", "first_agent", "agents", "lr", "dqn.gamma", "dqn.target_every",
             "model.input_scaling", "model.output_scaling")


def per_agent(config: DQNRunConfig) -> tuple[str, ...]:
    """The config paths that may differ between members of one pack."""
    switches = circuits.get(config.model.family).agent_switches(config.model)
    return PER_AGENT + tuple(f"model.{s}" for s in switches)


def structure_key(config: DQNRunConfig) -> str:
    """What members of one pack must share: the config without its per-agent settings."""
    plain = to_dict(config)
    for path in per_agent(config):
        *parents, leaf = path.split(".")
        d = plain
        for p in parents:
            d = d[p]
        d.pop(leaf)
    return canonical_json(plain)


@dataclass(frozen=True)
class PackConfig:
    """Run kind ``dqn_pack``: several DQN configurations of one structure trained as one stack."""

    members: tuple[DQNRunConfig, ...] = field((), "the configurations, in stack order")

    def __post_init__(self):
        require(len(self.members) >= 1, "members", len(self.members), "a pack needs at least one configuration")
        keys = {structure_key(m) for m in self.members}
        require(len(keys) == 1, "members", len(self.members), "members must share one circuit structure")

    @property
    def device(self) -> str:
        return self.members[0].device

    @property
    def agents(self) -> int:
        return sum(m.agents for m in self.members)


def stack_config(pack: PackConfig) -> DQNRunConfig:
    """The one-configuration view of a pack: its structure, all its agents, every group's parameters."""
    first = pack.members[0]
    # The forward ignores both scaling flags; a ring on for any member is switched off per agent (settings).
    ring = any(m.model.entanglement for m in pack.members)
    model = replace(first.model, input_scaling=True, output_scaling=True, entanglement=ring)
    return replace(first, agents=pack.agents, first_agent=0, model=model)


def settings(pack: PackConfig) -> AgentSettings:
    """Per-agent seeds, indices, gamma, C, learning rates (0 where a member keeps a group fixed) and, where
    members differ in it, entanglement."""
    agents, gamma, target_every, ring, lrs = [], [], [], [], {}
    for m in pack.members:
        agents += [(m.seed, k) for k in range(m.first_agent, m.first_agent + m.agents)]
        gamma += [m.dqn.gamma] * m.agents
        target_every += [m.dqn.target_every] * m.agents
        ring += [m.model.entanglement] * m.agents
    offset = 0
    for m in pack.members:
        for name, lr in param_learning_rates(Model(m.model), m.lr).items():
            lrs.setdefault(name, np.zeros(pack.agents))[offset : offset + m.agents] = lr
        offset += m.agents
    same = lambda xs: xs[0] if len(set(xs)) == 1 else np.asarray(xs)  # noqa: E731  (a number keeps the arithmetic)
    lrs = {k: same(list(v)) if (v > 0).all() else v for k, v in lrs.items()}
    entangled = np.asarray(ring) if len(set(ring)) > 1 else None
    return AgentSettings(agents, same(gamma), np.asarray(target_every, dtype=np.int64), lrs, entangled)


def split(pack: PackConfig, metrics: Metrics) -> list[Metrics]:
    """Each member's metrics, as its own run would have returned them."""
    out, offset = [], 0
    total = max(pack.agents, 1)
    for m in pack.members:
        rows = slice(offset, offset + m.agents)
        offset += m.agents
        out.append(select_agents(metrics, rows, pack.agents, share=m.agents / total))
    return out


def select_agents(metrics: Metrics, rows: slice, agents: int, share: float = 1.0) -> Metrics:
    """Rows ``rows`` of every per-agent metric; per-step series trimmed to those agents' length."""
    clock = metrics.get(SERIES_CLOCK)
    length = int((~np.isnan(clock[rows])).sum(1).max(initial=0)) if clock is not None else 0
    out: Metrics = {}
    for name, value in metrics.items():
        v = np.asarray(value)
        if v.ndim == 0:
            out[name] = np.array(v * share) if name == "wall_seconds" else v
        elif is_series(name):
            out[name] = v[rows, :length].copy()
        elif v.shape[0] == agents:
            out[name] = v[rows].copy()
        else:
            out[name] = v
    return out


def execute(pack: PackConfig, progress: Progress | None = None) -> Metrics:
    """Run kind ``dqn_pack``: the stacked metrics of all members (see :func:`split`)."""
    return train(stack_config(pack), progress, settings=settings(pack))


def check_state(pack: PackConfig, blob) -> None:
    """Raise ValueError unless a checkpoint is of this pack's agents and episodes (``study store check``)."""
    check_stack_blob(blob, settings(pack).agents, pack.members[0].dqn.episodes)


def work(pack: PackConfig) -> dict:
    parts = [dqn.work(m) for m in pack.members]
    return {"members": len(parts), **{k: sum(p[k] for p in parts) for k in parts[0]}}


def estimate_seconds(pack: PackConfig) -> float:
    """Estimated wall time of the whole stack (one calibration at the stack's size)."""
    return dqn.estimate_seconds(stack_config(pack))


def memory_bytes(pack: PackConfig) -> dict[str, int]:
    """A pack trains its members as one stack: their parts add up."""
    total: dict[str, int] = {}
    for member in pack.members:
        for k, v in dqn.memory_bytes(member).items():
            total[k] = total.get(k, 0) + v
    return total


class PackKind(RunKind):
    """Run kind ``dqn_pack``: ``dqn`` runs of one circuit structure trained as one stack."""

    config, execute, work = PackConfig, staticmethod(execute), staticmethod(work)
    estimate_seconds, memory_bytes = staticmethod(estimate_seconds), staticmethod(memory_bytes)

    def group(self, config: DQNRunConfig) -> str:
        return structure_key(config)

    def pack(self, configs: Sequence[DQNRunConfig]) -> PackConfig:
        return PackConfig(tuple(configs))

    def unpack(self, pack: PackConfig, metrics: Metrics) -> list[Metrics]:
        return split(pack, metrics)


PACK = PackKind()
