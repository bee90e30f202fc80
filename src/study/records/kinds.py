"""The kinds of run a sweep can hold, and the one class every kind implements.

A run kind is one :class:`RunKind` object: its typed config class, ``execute(config, progress)``
(returns the run's metrics as a flat ``dict[str, numpy.ndarray]``, what the store writes), the
size of a run (``work``), its predicted wall time (``estimate_seconds``, from a short cached
calibration) and memory (``memory_bytes``), whether it computes on its config's device, and how
the scheduler may pack several runs into one task or split one run into agent slices.
``progress``, when given, is called as ``progress(done, total, **postfix)`` so that executors
can drive a tqdm bar. The registry :data:`KINDS` names each kind's module and object; a kind's
module is imported only when the kind is first asked for (most kinds import torch).
"""
from __future__ import annotations

import importlib
from typing import Any, ClassVar, Protocol, Sequence

import numpy as np

from ..base.config import ConfigError

Metrics = dict[str, np.ndarray]


class Progress(Protocol):
    def __call__(self, done: int, total: int, **postfix: Any) -> None: ...


class RunKind:
    """What the pipeline asks of one kind of run; a kind module defines one subclass object.

    Packing and sharding are optional. A kind that names a ``pack_kind`` may have runs that share
    that kind's :meth:`group` trained together as one run of it (its :meth:`pack`, then
    :meth:`unpack` into each member's metrics); one that names a ``shard_kind`` may have a big run
    (a config with ``agents``) split into agent slices, runs of that kind (its :meth:`slice`, then
    :meth:`merge`).
    """

    config: ClassVar[type]
    uses_device: ClassVar[bool] = True  # False: computes on the CPU whatever its config's device says
    pack_kind: ClassVar[str | None] = None
    shard_kind: ClassVar[str | None] = None

    def execute(self, config: Any, progress: Progress | None = None) -> Metrics:
        raise NotImplementedError

    def work(self, config: Any) -> dict:
        """The size of a run (agents, steps...) for `study plan`."""
        return {}

    def estimate_seconds(self, config: Any) -> float | None:
        """Predicted wall time on this machine; None where the kind cannot say."""
        return None

    @property
    def estimates(self) -> bool:
        """Whether this kind predicts its wall time (overrides :meth:`estimate_seconds`)."""
        return type(self).estimate_seconds is not RunKind.estimate_seconds

    def memory_bytes(self, config: Any) -> dict[str, float]:
        """Bytes per part of one run (state vectors, replay buffer...) for the preflight check; {} unknown."""
        return {}

    def group(self, config: Any) -> str:
        """(pack kinds) What runs packed together must share."""
        raise NotImplementedError

    def pack(self, configs: Sequence[Any]) -> Any:
        """(pack kinds) The config of one run that trains ``configs`` together."""
        raise NotImplementedError

    def unpack(self, pack: Any, metrics: Metrics) -> list[Metrics]:
        """(pack kinds) Each member's metrics, as its own run would have returned them."""
        raise NotImplementedError

    def slice(self, config: Any, first: int, agents: int) -> Any:
        """(shard kinds) The config of agents first .. first + agents - 1 of run ``config``."""
        raise NotImplementedError

    def merge(self, parts: Sequence[Metrics]) -> Metrics:
        """(shard kinds) One run's metrics from its agent slices, in order."""
        raise NotImplementedError


KINDS: dict[str, str] = {  # name -> "module:object"
    "dqn": "study.trainers.dqn:DQN",
    "dqn_shard": "study.trainers.dqn:DQN_SHARD",  # a slice of agents of a dqn run (study.pipeline.scheduling)
    "dqn_pack": "study.trainers.packing:PACK",  # dqn runs of one structure trained as one stack
    "barren_plateau": "study.trainers.barren_plateau:KIND",
    "supervised": "study.trainers.supervised:KIND",
}


def register(name: str, entry: str) -> None:
    """Add kind ``name`` (``"module:object"``) to :data:`KINDS`, the registry of this process. A pool or Dask
    worker registers the kind its task carries (a kind registered at run time, like the tests' toy kind, is not
    in a fresh process's table); a name keeps its first entry: another one for it is an error, not a swap."""
    known = KINDS.setdefault(name, entry)
    if known != entry:
        raise ValueError(f"kind {name!r} is {known!r} here; refusing to register it as {entry!r}")


def kind(name: str) -> RunKind:
    """The registered kind ``name`` (its module imported on first use); unknown names fail naming the choices."""
    if name not in KINDS:
        raise ConfigError(f"kind={name!r}: unknown run kind; known kinds: {', '.join(KINDS)}")
    module, attr = KINDS[name].split(":")
    return getattr(importlib.import_module(module), attr)


def config_class(name: str) -> type:
    return kind(name).config
