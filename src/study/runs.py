"""The kinds of run a sweep can hold, and the one interface every kind implements.

A run kind is a typed config class plus a function ``execute(config, progress)``
that returns its metrics as a flat ``dict[str, numpy.ndarray]`` (what the
store writes). ``progress``, when given, is called as
``progress(done, total, **postfix)`` so that executors can drive a tqdm bar.
``work(config)`` describes the size of a run (for example agents and
environment steps) and ``estimate_seconds(config)`` predicts its wall time on
this machine from a short, cached calibration. Kinds live in their own modules and are imported only when used.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .config import ConfigError

Metrics = dict[str, np.ndarray]


class Progress(Protocol):
    def __call__(self, done: int, total: int, **postfix: Any) -> None: ...


@dataclass(frozen=True)
class RunKind:
    """Where a kind's config class and functions live (module path, attribute names)."""

    module: str
    config: str
    execute: str = "execute"
    work: str = "work"  # work(config) -> dict: runs, agents, steps... for `study plan`
    estimate: str = "estimate_seconds"  # estimate_seconds(config) -> float, from a short calibration

    def load(self, attr: str) -> Any:
        return getattr(importlib.import_module(self.module), getattr(self, attr))


KINDS: dict[str, RunKind] = {
    "dqn": RunKind("study.dqn", "DQNRunConfig"),
    "dqn_shard": RunKind("study.dqn", "DQNRunConfig"),  # a slice of agents of a dqn run (study.scheduling)
    "dqn_pack": RunKind("study.packing", "PackConfig"),  # dqn runs of one structure trained as one stack
    "barren_plateau": RunKind("study.barren_plateau", "BarrenPlateauConfig"),
    "supervised": RunKind("study.supervised", "SupervisedConfig"),
}


def kind(name: str) -> RunKind:
    """The registered kind ``name``; unknown names fail naming the choices."""
    if name not in KINDS:
        raise ConfigError(f"kind={name!r}: unknown run kind; known kinds: {', '.join(KINDS)}")
    return KINDS[name]


def config_class(name: str) -> type:
    return kind(name).load("config")


def available_device(name: str):
    """The torch device ``name``; where it is missing (cuda without CUDA) a ConfigError in one line.

    Every run kind calls it before any compute, so ``--device cuda`` on a machine without CUDA stops
    the run up front instead of deep inside torch.
    """
    import torch  # heavy: loaded only once a run is about to compute

    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        why = "this torch has no CUDA" if torch.version.cuda is None else "no CUDA device is visible"
        raise ConfigError(f"device={name!r}: CUDA is not available on this machine ({why}); use --device cpu")
    if device.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"device={name!r}: MPS is not available on this machine; use --device cpu")
    return device
