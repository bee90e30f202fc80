"""Gymnasium environments and the paper's observation preprocessing (docs/study.md#s3).

``CartPole-v0``: 200 steps, solved at a 100-episode mean >= 195; its raw,
unbounded observations are the features.
``Acrobot-v1``: 500 steps, solved at a 100-episode mean >= -100; its six
observations (cos th1, sin th1, cos th2, sin th2, w1, w2) are reduced to four
bounded features.
A circuit family may transform the features further (``observe`` in study.circuits). A new environment
is one :data:`ENVS` entry, its feature map included.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Callable

import gymnasium as gym
import numpy as np

from . import circuits
from .config import ConfigError


def _raw(obs: np.ndarray) -> np.ndarray:
    """The raw observations are the features (CartPole)."""
    return obs


@dataclass(frozen=True)
class EnvSpec:
    """What the trainer needs to know of an environment."""

    id: str
    features: int  # size of the preprocessed observation
    actions: int
    max_steps: int
    solve_threshold: float  # mean return over the last 100 episodes that counts as solved
    # Share of the time limit the slowest agent's episodes last on average, which sets a run's tick count in
    # `study plan`; measured on the paper-profile reference runs (the per-agent lengths in reports/paper/digests).
    episode_fraction: float
    unbounded: bool = False  # features are raw, unbounded observations (circuit families may squash them)
    to_features: Callable[[np.ndarray], np.ndarray] = _raw  # observations (..., raw) -> features (..., features)


def _acrobot_features(obs: np.ndarray) -> np.ndarray:
    """The angles come back from their cosines; the velocities (|w1| <= 4pi, |w2| <= 9pi) map to [0, 2pi]."""
    cos1, cos2, w1, w2 = obs[..., 0], obs[..., 2], obs[..., 4], obs[..., 5]
    return np.stack(
        [
            np.arccos(np.clip(cos1, -1, 1)),
            np.arccos(np.clip(cos2, -1, 1)),
            (w1 + 4 * math.pi) / (8 * math.pi) * 2 * math.pi,
            (w2 + 9 * math.pi) / (18 * math.pi) * 2 * math.pi,
        ],
        axis=-1,
    )


ENVS = {
    # episode_fraction, per stack of the reference runs: CartPole 0.44 (a large target period C, which learns late)
    # to 0.95 (mean 0.80, 27 stacks); Acrobot 0.5 (6 to 12 qubits, whose agents learn the swing-up, which ends
    # episodes early) to 1.0 (mean 0.88, 35 stacks). tests/test_dqn_calibrate.py checks that these values,
    # rounded to 0.05, stay within 0.05 of the means.
    "CartPole-v0": EnvSpec("CartPole-v0", 4, 2, 200, 195.0, episode_fraction=0.8, unbounded=True),
    "Acrobot-v1": EnvSpec("Acrobot-v1", 4, 3, 500, -100.0, to_features=_acrobot_features, episode_fraction=0.9),
}


def env_spec(env_id: str) -> EnvSpec:
    """The EnvSpec of a supported environment; others fail naming the choices."""
    if env_id not in ENVS:
        raise ConfigError(f"env={env_id!r}: unsupported environment; choose one of {', '.join(ENVS)}")
    return ENVS[env_id]


def make_env(env_id: str) -> gym.Env:
    """A real gymnasium environment, with its registered time limit."""
    env_spec(env_id)
    # gymnasium flags CartPole-v0 as out of date, once in every process, worker processes included, where it
    # splits the progress bars; v0 is kept on purpose: the paper's 200-step environment, solved at 195
    # (README, "Environments and choices"), so the notice is silenced here.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*CartPole-v0 is out of date", category=DeprecationWarning)
        return gym.make(env_id, disable_env_checker=True)  # the checker only inspects the first steps


_PLAIN = (bool, int, float, str, np.ndarray, type(None))  # what env_state keeps of each layer's attributes


def _layers(env: gym.Env) -> list:
    """The environment's wrappers, outermost first, then the environment itself."""
    out = [env]
    while "env" in vars(out[-1]):
        out.append(vars(out[-1])["env"])
    return out


def env_state(env: gym.Env) -> list[dict]:
    """What a checkpoint keeps of an environment, as plain data: each layer's numbers and arrays (the physics state,
    the step count of the time limit) and its random stream (docs/store.md#checkpoints-within-a-run)."""
    out = []
    for layer in _layers(env):
        rng = vars(layer).get("_np_random")
        out.append({"values": {k: v for k, v in vars(layer).items() if isinstance(v, _PLAIN)},
                    "rng": rng.bit_generator.state if isinstance(rng, np.random.Generator) else None})
    return out


def set_env_state(env: gym.Env, state: list[dict]) -> None:
    """Put an :func:`env_state` back into a fresh environment of the same id (reset once, so that it has a stream)."""
    layers = _layers(env)
    if len(layers) != len(state):
        raise ValueError(f"environment state of {len(state)} layers, the environment has {len(layers)}")
    for layer, saved in zip(layers, state, strict=True):
        vars(layer).update(saved["values"])
        if saved["rng"] is not None:
            vars(layer)["_np_random"].bit_generator.state = saved["rng"]


def preprocess(env_id: str, obs: np.ndarray, family: str) -> np.ndarray:
    """Observations (..., raw) -> model features (..., 4): the environment's features, then the family's
    transform (docs/study.md#s3)."""
    return circuits.get(family).observe(features(env_id, obs), env_spec(env_id))


def features(env_id: str, obs: np.ndarray) -> np.ndarray:
    """The environment's features of observations (..., raw), the same for every family (docs/study.md#s3)."""
    return env_spec(env_id).to_features(np.asarray(obs, dtype=np.float64))
