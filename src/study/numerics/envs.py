"""Gymnasium environments and the paper's observation preprocessing (docs/study.md#s3).

``CartPole-v0``: 200 steps, solved at a 100-episode mean >= 195; its raw,
unbounded observations are the features.
``Acrobot-v1``: 500 steps, solved at a 100-episode mean >= -100; its six
observations (cos th1, sin th1, cos th2, sin th2, w1, w2) are reduced to four
bounded features.
A circuit family may transform the features further (``observe`` in study.numerics.circuits). A new environment
is one :data:`ENVS` entry, its feature map included.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Callable

import gymnasium as gym
import numpy as np

from ..base.config import ConfigError
from . import circuits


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
    # episodes early) to 1.0 (mean 0.88, 35 stacks). tests/trainers/test_dqn_calibrate.py checks that these values,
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


# --------------------------------------------------------------------------- stacked environments


class StackedEnvs:
    """One copy of a gymnasium environment per agent, stepped as numpy arrays over the agents.

    CartPole-v0 and Acrobot-v1 (with their registered time limits) are rewritten here with the
    agents as the last axis of every state variable; each step reproduces gymnasium's bits agent by
    agent (tests/numerics/test_envs.py, against gymnasium over thousands of steps and resets): the same
    expressions in the same order, every state variable a contiguous array (numpy's SIMD
    transcendentals then take the same path as on gymnasium's scalars), and where gymnasium squares
    a numpy scalar with ``**`` (libm's pow) ``np.float_power``. Agent k's reset stream is its own
    generator, seeded as gymnasium's ``reset(seed=...)`` seeds it.
    """

    max_steps: int  # the registered time limit

    def __init__(self, seeds):
        """Agent k's environment reset with seed ``seeds[k]``; :meth:`first_obs` gives its first observation."""
        from gymnasium.utils import seeding

        self.rngs = [seeding.np_random(int(s))[0] for s in seeds]
        A = len(self.rngs)
        self.state = np.zeros((4, A))  # one contiguous row per state variable
        self.elapsed = np.zeros(A, dtype=np.int64)
        self._first = np.stack([self.reset(k) for k in range(A)])

    def __len__(self) -> int:
        return len(self.rngs)

    def first_obs(self) -> np.ndarray:
        """The observations (A, raw) of the first resets."""
        return self._first

    def reset(self, k: int) -> np.ndarray:
        """Reset agent k's environment from its own stream; its observation (raw,)."""
        drawn = self._draw(self.rngs[k])
        self.state[:, k] = drawn
        self.elapsed[k] = 0
        return self._obs(drawn[:, None])[0]  # in the drawn precision, as gymnasium (float32 on Acrobot)

    def step(self, idx: np.ndarray, actions: np.ndarray):
        """One step of the agents ``idx``: observations (n, raw) float32, rewards (n,), terminated, truncated."""
        new, terms, rewards = self._dynamics(np.ascontiguousarray(self.state[:, idx]), np.asarray(actions))
        self.state[:, idx] = new
        self.elapsed[idx] += 1
        return self._obs(new), rewards, terms, self.elapsed[idx] >= self.max_steps

    def close(self) -> None:
        """Nothing to release (the same call as a gymnasium environment's)."""

    def _draw(self, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def _dynamics(self, s: np.ndarray, a: np.ndarray):
        raise NotImplementedError

    def _obs(self, s: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def agent_states(self) -> list[dict]:
        """Per agent, as plain data (a checkpoint): its physics state, time-limit counter and reset stream."""
        return [{"physics": self.state[:, k].copy(), "elapsed": int(self.elapsed[k]),
                 "rng": self.rngs[k].bit_generator.state} for k in range(len(self))]

    def load_agent_states(self, saved: list) -> None:
        """Put :meth:`agent_states` back; an entry may also be the :func:`env_state` of a gymnasium environment of
        this id (checkpoints written before the stacks)."""
        if len(saved) != len(self):
            raise ValueError(f"environment states of {len(saved)} agents, the stack has {len(self)}")
        for k, s in enumerate(saved):
            s = _from_gym_state(s) if isinstance(s, list) else s
            self.state[:, k] = np.asarray(s["physics"], dtype=np.float64)
            self.elapsed[k] = s["elapsed"]
            self.rngs[k].bit_generator.state = s["rng"]


def _from_gym_state(layers: list[dict]) -> dict:
    """The physics state, time-limit counter and stream of a gymnasium environment's :func:`env_state`."""
    values = [layer["values"] for layer in layers]
    return {"physics": next(v["state"] for v in values if isinstance(v.get("state"), np.ndarray)),
            "elapsed": next(int(v["_elapsed_steps"]) for v in values if "_elapsed_steps" in v),
            "rng": next(layer["rng"] for layer in layers if layer["rng"] is not None)}


class CartPoleStack(StackedEnvs):
    """gymnasium's CartPole-v0 (CartPoleEnv, Euler integration, TimeLimit 200)."""

    max_steps = 200
    gravity, masscart, masspole, length, force_mag, tau = 9.8, 1.0, 0.1, 0.5, 10.0, 0.02
    total_mass = masspole + masscart
    polemass_length = masspole * length
    theta_threshold_radians = 12 * 2 * math.pi / 360
    x_threshold = 2.4

    def _draw(self, rng):
        return rng.uniform(low=-0.05, high=0.05, size=(4,))

    def _obs(self, s):
        return s.T.astype(np.float32)

    def _dynamics(self, s, a):
        x, x_dot, theta, theta_dot = s
        force = np.where(a == 1, self.force_mag, -self.force_mag)
        costheta = np.cos(theta)
        sintheta = np.sin(theta)
        temp = (force + self.polemass_length * np.square(theta_dot) * sintheta) / self.total_mass
        thetaacc = (self.gravity * sintheta - costheta * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * np.square(costheta) / self.total_mass))
        xacc = temp - self.polemass_length * thetaacc * costheta / self.total_mass
        x = x + self.tau * x_dot
        x_dot = x_dot + self.tau * xacc
        theta = theta + self.tau * theta_dot
        theta_dot = theta_dot + self.tau * thetaacc
        terminated = ((x < -self.x_threshold) | (x > self.x_threshold)
                      | (theta < -self.theta_threshold_radians) | (theta > self.theta_threshold_radians))
        return np.stack([x, x_dot, theta, theta_dot]), terminated, np.ones(len(a))


class AcrobotStack(StackedEnvs):
    """gymnasium's Acrobot-v1 (AcrobotEnv, "book" dynamics, one RK4 step of dt = 0.2, TimeLimit 500)."""

    max_steps = 500
    dt = 0.2
    m1 = m2 = l1 = 1.0
    lc1 = lc2 = 0.5
    I1 = I2 = 1.0
    g = 9.8
    MAX_VEL_1, MAX_VEL_2 = 4 * math.pi, 9 * math.pi
    TORQUES = np.array([-1.0, 0.0, +1])

    def _draw(self, rng):
        return rng.uniform(low=-0.1, high=0.1, size=(4,)).astype(np.float32)

    def _obs(self, s):
        return np.stack([np.cos(s[0]), np.sin(s[0]), np.cos(s[1]), np.sin(s[1]), s[2], s[3]], axis=1).astype(np.float32)

    def _dsdt(self, y):
        m1, m2, l1, lc1, lc2, I1, I2, g, pi = self.m1, self.m2, self.l1, self.lc1, self.lc2, self.I1, self.I2, \
            self.g, math.pi
        theta1, theta2, dtheta1, dtheta2, a = y
        sq = lambda v: np.float_power(v, 2.0)  # noqa: E731  (gymnasium's ** of a numpy scalar: libm's pow)
        d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * np.cos(theta2)) + I1 + I2
        d2 = m2 * (lc2**2 + l1 * lc2 * np.cos(theta2)) + I2
        phi2 = m2 * lc2 * g * np.cos(theta1 + theta2 - pi / 2.0)
        phi1 = (
            -m2 * l1 * lc2 * sq(dtheta2) * np.sin(theta2)
            - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * np.sin(theta2)
            + (m1 * lc1 + m2 * l1) * g * np.cos(theta1 - pi / 2)
            + phi2
        )
        ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * sq(dtheta1) * np.sin(theta2) - phi2) / (
            m2 * lc2**2 + I2 - sq(d2) / d1)
        ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
        return np.stack([dtheta1, dtheta2, ddtheta1, ddtheta2, np.zeros_like(a)])

    def _dynamics(self, s, a):
        y0 = np.concatenate([s, self.TORQUES[a][None]])  # (5, n): gymnasium's state augmented with the torque
        dt = self.dt - 0  # rk4 over t = [0, dt]
        dt2 = dt / 2.0
        k1 = self._dsdt(y0)
        k2 = self._dsdt(y0 + dt2 * k1)
        k3 = self._dsdt(y0 + dt2 * k2)
        k4 = self._dsdt(y0 + dt * k3)
        ns = (y0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))[:4]
        ns = np.stack([_wrap(ns[0], -math.pi, math.pi), _wrap(ns[1], -math.pi, math.pi),
                       np.minimum(np.maximum(ns[2], -self.MAX_VEL_1), self.MAX_VEL_1),
                       np.minimum(np.maximum(ns[3], -self.MAX_VEL_2), self.MAX_VEL_2)])
        terminated = -np.cos(ns[0]) - np.cos(ns[1] + ns[0]) > 1.0
        return ns, terminated, np.where(terminated, 0.0, -1.0)


def _wrap(x: np.ndarray, m: float, M: float) -> np.ndarray:
    """gymnasium's acrobot.wrap, element by element: subtract (then add) M - m until m <= x <= M."""
    diff = M - m
    while (high := x > M).any():
        x = np.where(high, x - diff, x)
    while (low := x < m).any():
        x = np.where(low, x + diff, x)
    return x


STACKS = {"CartPole-v0": CartPoleStack, "Acrobot-v1": AcrobotStack}


def make_stack(env_id: str, seeds) -> StackedEnvs:
    """One environment per seed, stepped together (:class:`StackedEnvs`), agent k's reset with ``seeds[k]``."""
    env_spec(env_id)
    return STACKS[env_id](seeds)
