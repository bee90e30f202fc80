"""A small but real run kind for the store/sweep/executor tests: seeded per-agent SGD regression.

Each agent fits a random linear target with minibatch SGD in numpy (elementwise
ops only, so results are bit-identical across processes and thread counts).
Setting the environment variable STUDY_TOY_CRASH_FILE to an existing file makes
the first run that reaches half its steps delete that file and os._exit(),
which is how the tests kill a worker mid-run without changing any config hash;
STUDY_TOY_CRASH_SEED=N makes every run with seed N do the same, every time.
STUDY_TOY_FAIL="execute:message" (or "estimate:message") makes every run (or
time estimate) raise RuntimeError(message).
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from study.base.config import field, require
from study.records import kinds
from study.records.kinds import RunKind

NAME = "toy"
CRASH_ENV = "STUDY_TOY_CRASH_FILE"
CRASH_SEED_ENV = "STUDY_TOY_CRASH_SEED"
FAIL_ENV = "STUDY_TOY_FAIL"


@dataclass(frozen=True)
class ToyEnv:
    id: Literal["Line-v0", "Plane-v0"] = field("Line-v0", "target family: Line-v0 (noise 0.1) or Plane-v0 (noise 0.5)")
    steps: int = field(40, "SGD steps per agent")

    def __post_init__(self):
        require(self.steps >= 1, "env.steps", self.steps, "must be at least 1")


@dataclass(frozen=True)
class ToyModel:
    family: Literal["sgd", "momentum"] = field("sgd", "update rule")
    width: int = field(3, "number of features")
    features: tuple[str, ...] = field(("x0", "x1", "x2"), "one name per feature (length = width)")
    lr: float = field(0.05, "learning rate")

    def __post_init__(self):
        require(self.width >= 1, "model.width", self.width, "must be at least 1")
        require(len(self.features) == self.width, "model.features", list(self.features),
                f"needs one name per feature (width {self.width})")


@dataclass(frozen=True)
class ToyConfig:
    agents: int = field(2, "independent agents")
    batch: int = field(4, "minibatch size")
    seed: int = field(0, "seed of agent 0; agent a uses seed + a")
    device: Literal["cpu", "cuda"] = field("cpu", "accepted for parity with real kinds; numpy ignores it")
    sleep: float = field(0.0, "seconds to sleep per step (makes runs overlap in tests)")
    env: ToyEnv = field(ToyEnv(), "target")
    model: ToyModel = field(ToyModel(), "model")

    def __post_init__(self):
        require(self.agents >= 1, "agents", self.agents, "must be at least 1")
        require(self.batch >= 1, "batch", self.batch, "must be positive")


def _maybe_fail(where: str) -> None:
    spec = os.environ.get(FAIL_ENV, "")
    if spec.startswith(where + ":"):
        raise RuntimeError(spec.split(":", 1)[1])


def _maybe_crash(seed: int) -> None:
    if os.environ.get(CRASH_SEED_ENV) == str(seed):
        os._exit(13)
    path = os.environ.get(CRASH_ENV)
    if not path:
        return
    try:
        os.remove(path)  # only one process wins the removal, so the crash happens once
    except FileNotFoundError:
        return
    os._exit(13)


def execute(config: ToyConfig, progress=None) -> dict[str, np.ndarray]:
    """Train every agent; metrics: loss (agents, steps), weights (agents, width), target (agents, width)."""
    _maybe_fail("execute")
    A, S, W, B = config.agents, config.env.steps, config.model.width, config.batch
    noise = 0.1 if config.env.id == "Line-v0" else 0.5
    rngs = [np.random.default_rng(config.seed + a) for a in range(A)]
    target = np.stack([r.normal(size=W) for r in rngs])
    w = np.zeros((A, W))
    vel = np.zeros((A, W))
    loss = np.zeros((A, S))
    t0 = time.perf_counter()
    for s in range(S):
        if s == S // 2:
            _maybe_crash(config.seed)
        x = np.stack([r.normal(size=(B, W)) for r in rngs])  # (A, B, W)
        eps = np.stack([r.normal(size=B) for r in rngs]) * noise
        y = (x * target[:, None, :]).sum(-1) + eps
        err = (x * w[:, None, :]).sum(-1) - y  # (A, B)
        loss[:, s] = (err**2).mean(-1)
        grad = 2 * (err[:, :, None] * x).mean(1)
        if config.model.family == "momentum":
            vel = 0.9 * vel + grad
            grad = vel
        w = w - config.model.lr * grad
        if config.sleep:
            time.sleep(config.sleep)
        if progress is not None:
            rate = A * (s + 1) / max(time.perf_counter() - t0, 1e-9)
            progress(s + 1, S, loss=float(loss[:, s].mean()), agent_steps_per_s=round(rate))
    return {"loss": loss, "weights": w, "target": target}


def work(config: ToyConfig) -> dict:
    return {"agents": config.agents, "steps": config.env.steps, "agent_steps": config.agents * config.env.steps}


def estimate_seconds(config: ToyConfig) -> float:
    _maybe_fail("estimate")
    return config.agents * config.env.steps * 2e-6 + config.env.steps * config.sleep


class ToyKind(RunKind):
    """The toy kind's object; it calls the module's functions, so that tests can replace them."""

    config = ToyConfig
    uses_device = False  # numpy only: the preflight check of the device does not apply

    def execute(self, config, progress=None):
        return execute(config, progress)

    def work(self, config):
        return work(config)

    def estimate_seconds(self, config):
        return estimate_seconds(config)

    def memory_bytes(self, config):
        fn = globals().get("memory_bytes")  # a test may add one
        return fn(config) if fn is not None else {}


KIND = ToyKind()


def register() -> None:
    """Add the toy kind to study.records.kinds.KINDS (executors carry it to their workers)."""
    kinds.register(NAME, "toykind:KIND")


register()
