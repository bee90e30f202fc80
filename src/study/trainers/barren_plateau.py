"""Barren-plateau variance at the first DQN step (docs/study.md#s6, paper Fig. 8 / Table 6; claim 8 of S9).

For every n in ``qubits``: ``agents`` full-encoding UQCs (L layers, CZ ring,
phi, w, b ~ U[0, 2 pi], w_out fixed at 1, ``skolik`` rescaling as on CartPole)
take their first training step on CartPole-v0 and we record the norm of the
gradient of the DQN loss over all parameters (w_out included, docs/study.md#s4).

Choices, all of them the literal first step of docs/study.md#s4 with C = 1:

- Agent k resets its own CartPole-v0 with a seed drawn from ``seed`` and k,
  takes one uniformly random action (epsilon = 1) and stores that transition;
  the UQC sees the raw observation (docs/study.md#s3). The transition of agent k does
  not depend on n or on the cost, and the parameters of agent k at a given n
  are the same for both costs (common random numbers make the two curves
  directly comparable).
- The batch of ``batch_size`` transitions drawn with replacement from a
  one-transition buffer is ``batch_size`` copies of it. The MSE over identical
  rows equals the loss of the single row, so by default (``dedupe``) the
  gradient is computed on the unique transition; tests/trainers/test_barren_plateau.py
  checks that this equals the gradient over the full batch of copies.
- Target = online parameters (C = 1), target values without gradient
  (study.trainers.dqn.td_loss).
- Variance over agents is the unbiased sample variance (ddof = 1,
  :func:`gradient_variance`); the same sampler reproduces Cerezo et al.'s
  closed forms in the tests.
- Fits: natural log of the variance, least squares; exponential
  ``log Var = slope * n + c`` and polynomial ``log Var = slope * log n + c``.
- Agents are processed ``chunk`` at a time; memory grows linearly with the
  chunk, about 36 MB per agent at n = 16 (complex64, autograd graph of one
  online circuit plus the target forward). Measured peak RSS of a whole
  16-qubit run: 0.35 GB with chunk 4, 0.81 GB with the default 16, 1.38 GB
  with 32; the time per agent hardly changes between them on CPU.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache, partial
from typing import Literal, Mapping

import numpy as np
import torch

from ..base import calibrate
from ..base.config import derive_seed, field, from_dict, require, require_device, require_even_qubits
from ..judging.verdict import linear_fits
from ..numerics.circuits import fast, half_z_observables
from ..numerics.envs import make_env, preprocess
from ..numerics.gradients import grad_norms, loss_and_grads
from ..numerics.models import Model, ModelConfig
from ..records import checkpoint
from ..records.devices import available_device
from ..records.kinds import Metrics, Progress, RunKind
from ..records.preflight import complex_bytes, graph_states

ENV_ID = "CartPole-v0"


@dataclass(frozen=True)
class BarrenPlateauConfig:
    """One cost function of the Fig. 8 study (docs/study.md#s6)."""

    qubits: tuple[int, ...] = field((2, 4, 6, 8, 10, 12, 14, 16), "numbers of qubits n (even, >= 2)")
    n_layers: int = field(5, "UQC layers L")
    agents: int = field(1000, "independently initialised agents per n")
    batch_size: int = field(16, "replay batch size of the first step (copies of the one stored transition)")
    cost: Literal["local", "global"] = field("local", "local: two half Z products; global: Z0..Z{n-1} and X0..X{n-1}")
    gamma: float = field(0.99, "discount factor")
    seed: int = field(0, "master seed: agent k's environment, action and parameters derive from it")
    chunk: int = field(16, "agents per batched gradient call (bounds memory: ~36 MB per agent at n = 16)")
    dedupe: bool = field(True, "compute on the unique stored transition (same gradient as batch_size copies)")
    precision: Literal["complex64", "complex128"] = field("complex64", "state-vector precision")
    device: str = field("cpu", "torch device, e.g. cpu or cuda; auto in a sweep picks the faster per run")
    arithmetic: Literal["exact", "fast"] = fast.arithmetic_field()

    def __post_init__(self):
        require_even_qubits("qubits", self.qubits, "the local cost splits the qubits in halves")
        require(self.n_layers >= 1, "n_layers", self.n_layers, "must be >= 1")
        require(self.agents >= 2, "agents", self.agents, "need at least 2 agents for a variance")
        require(self.batch_size >= 1, "batch_size", self.batch_size, "must be >= 1")
        require(self.cost in ("local", "global"), "cost", self.cost, "must be 'local' or 'global'")
        require(0.0 <= self.gamma <= 1.0, "gamma", self.gamma, "must lie in [0, 1]")
        require(self.chunk >= 1, "chunk", self.chunk, "must be >= 1")
        require(self.precision in ("complex64", "complex128"), "precision", self.precision,
                "must be 'complex64' or 'complex128'")
        require_device("device", self.device)
        fast.require_arithmetic("arithmetic", self.arithmetic)


def _as_config(config: BarrenPlateauConfig | dict) -> BarrenPlateauConfig:
    return from_dict(BarrenPlateauConfig, config) if isinstance(config, dict) else config


# --------------------------------------------------------------------------- model and data


def observables(n: int, cost: str) -> tuple[str, str]:
    """docs/study.md#s6: local = two half Z products, global = Z on every qubit and X on every qubit."""
    if cost == "local":
        return half_z_observables(n)
    if cost == "global":
        return "".join(f"Z{q}" for q in range(n)), "".join(f"X{q}" for q in range(n))
    raise ValueError(f"cost must be 'local' or 'global', got {cost!r}")


def model_config(config: BarrenPlateauConfig, n: int) -> ModelConfig:
    """Full-encoding UQC of S6: uniform_2pi init, no output scaling, skolik rescaling (CartPole)."""
    return ModelConfig(
        family="uqc_full",
        n_qubits=n,
        n_layers=config.n_layers,
        input_dim=4,
        observables=observables(n, config.cost),
        entanglement=True,
        input_scaling=True,
        output_scaling=False,
        rescaling="skolik",
        init="uniform_2pi",
        precision=config.precision,
    )


def param_seeds(seed: int, n: int, agents: int) -> list[int]:
    """Parameter seed of every agent at n (shared by both costs)."""
    return [derive_seed(seed, 1, n, k) for k in range(agents)]


def first_transitions(seed: int, agents: int) -> dict[str, np.ndarray]:
    """Each agent's first CartPole-v0 transition: own seeded reset, one uniformly random action (epsilon = 1)."""
    env = make_env(ENV_ID)
    s, a, r, s2, done = [], [], [], [], []
    try:
        for k in range(agents):
            env_seed = derive_seed(seed, 0, k)
            obs, _ = env.reset(seed=env_seed)
            action = int(np.random.default_rng(env_seed).integers(env.action_space.n))
            obs2, reward, terminated, truncated, _ = env.step(action)
            s.append(preprocess(ENV_ID, obs, "uqc_full"))
            a.append(action)
            r.append(float(reward))
            s2.append(preprocess(ENV_ID, obs2, "uqc_full"))
            done.append(float(terminated or truncated))  # docs/study.md#s4: done at termination and truncation
    finally:
        env.close()
    return {"s": np.array(s), "a": np.array(a), "r": np.array(r), "s2": np.array(s2), "done": np.array(done)}


def replay_batch(transitions: Mapping[str, np.ndarray], rows: slice, batch_size: int, dtype, device) -> tuple:
    """The (s, a, r, s', done) batch of agents ``rows``: batch_size copies of each agent's one transition."""
    def t(key, dt):
        x = torch.as_tensor(transitions[key][rows], dtype=dt, device=device)
        return x[:, None].expand(x.shape[0], batch_size, *x.shape[1:])

    return t("s", dtype), t("a", torch.long), t("r", dtype), t("s2", dtype), t("done", dtype)


def first_step_gradients(
    model: Model, params: dict[str, torch.Tensor], batch: tuple, gamma: float
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Loss (A,) and per-parameter gradients of the first DQN step, target = online (C = 1)."""
    target = {k: v.detach() for k, v in params.items()}
    return loss_and_grads(model, params, target, batch, gamma)


# --------------------------------------------------------------------------- run kind


def _chunks(config: BarrenPlateauConfig) -> list[slice]:
    A = config.agents
    return [slice(i, min(i + config.chunk, A)) for i in range(0, A, config.chunk)]


def check_state(config: BarrenPlateauConfig | dict, state) -> None:
    """Raise ValueError unless a saved (metrics, chunks done) fits this run: its qubits, chunks and shapes."""
    config = _as_config(config)
    checkpoint.check_item_state(state, config.qubits, {(n, r.start) for n in config.qubits for r in _chunks(config)},
                                lambda key: (len(config.qubits), config.agents))


def execute(config: BarrenPlateauConfig | dict, progress: Progress | None = None) -> Metrics:
    """Per n the per-agent gradient norm (and per-group norms and loss) of the first step.

    Returns ``qubits`` (len(qubits),) and ``grad_norm``, ``grad_norm_<group>``, ``loss``, each
    (len(qubits), agents).
    """
    config = _as_config(config)
    device = available_device(config.device)
    transitions = first_transitions(config.seed, config.agents)
    copies = 1 if config.dedupe else config.batch_size
    N, A = len(config.qubits), config.agents
    chunks = _chunks(config)
    ck = checkpoint.current()  # a killed run resumes after its last saved chunk, if it fits this run
    fits = partial(check_state, config)
    out, finished = (ck and ck.load_state(fits)) or ({"qubits": np.array(config.qubits, dtype=np.int64)}, set())
    total, done = N * len(chunks), len(finished)
    for i, n in enumerate(config.qubits):
        model = Model(model_config(config, n), arithmetic=config.arithmetic)
        seeds = param_seeds(config.seed, n, A)
        for rows in (r for r in chunks if (n, r.start) not in finished):
            params = model.init_params(seeds[rows], device)
            batch = replay_batch(transitions, rows, copies, model.dtype, device)
            loss, grads = first_step_gradients(model, params, batch, config.gamma)
            norms = grad_norms(model, grads)
            for name, v in {"loss": loss, **{f"grad_norm_{g}": norms[g] for g in model.groups()},
                            "grad_norm": norms["total"]}.items():
                out.setdefault(name, np.full((N, A), np.nan))[i, rows] = v.detach().double().cpu().numpy()
            finished.add((n, rows.start))
            if ck is not None:
                ck.tick_state((out, finished))
            done += 1
            if progress is not None:
                progress(done, total, n=n)
    return out


def work(config: BarrenPlateauConfig | dict) -> dict:
    """Size of a run: agents per n and circuit evaluations (online + target per stored row)."""
    config = _as_config(config)
    rows = 1 if config.dedupe else config.batch_size
    return {
        "runs": 1,
        "agents": config.agents,
        "qubits": list(config.qubits),
        "circuits": len(config.qubits) * config.agents * rows * 2,
    }


@lru_cache(maxsize=None)
def _calibrate(device: str, precision: str, chunk: int, rows: int, arithmetic: str = "exact") -> tuple[float, float]:
    """Seconds per agent a + b 2^n, from one timed chunk at n = 10 and n = 14 (cached per process)."""
    available_device(device)
    times = {}
    for n in (10, 14):
        cfg = BarrenPlateauConfig(qubits=(n,), agents=max(chunk, 2), chunk=chunk, precision=precision,
                                  device=device, dedupe=rows == 1, batch_size=rows, arithmetic=arithmetic)
        model = Model(model_config(cfg, n), arithmetic=arithmetic)
        params = model.init_params(range(chunk), device)
        g = torch.Generator().manual_seed(0)
        s = torch.randn((chunk, rows, 4), generator=g, dtype=model.dtype).to(device) * 0.05
        batch = (s, torch.zeros((chunk, rows), dtype=torch.long, device=device),
                 torch.ones((chunk, rows), dtype=model.dtype, device=device), s,
                 torch.zeros((chunk, rows), dtype=model.dtype, device=device))
        timing = calibrate.time_call(partial(first_step_gradients, model, params, batch, 0.99), repeats=2)
        times[n] = timing.best / chunk
    b = max((times[14] - times[10]) / (2**14 - 2**10), 0.0)
    a = max(times[10] - b * 2**10, 0.0)
    return a, b


def estimate_seconds(config: BarrenPlateauConfig | dict) -> float:
    """Predicted wall time from a short cached calibration (per-agent cost a + b 2^n, plus env resets)."""
    config = _as_config(config)
    rows = 1 if config.dedupe else config.batch_size
    a, b = _calibrate(config.device, config.precision, min(config.chunk, config.agents), rows, config.arithmetic)
    env_s = 2e-4 * config.agents
    return calibrate.Estimate(env_s + sum(config.agents * (a + b * 2**n) for n in config.qubits))


def memory_bytes(config: BarrenPlateauConfig) -> dict[str, float]:
    """Bytes of the state vectors (with their autograd graph) of the largest n."""
    rows = 1 if config.dedupe else config.batch_size
    chunk = min(config.chunk, config.agents)
    dim = 2 ** max(config.qubits)  # an integer: no overflow at many qubits
    return {"state vectors": chunk * rows * (graph_states(config.n_layers) + 2) * dim * complex_bytes(config.precision)}


class BarrenPlateauKind(RunKind):
    """Run kind ``barren_plateau``: the functions of this module."""

    config, execute, work = BarrenPlateauConfig, staticmethod(execute), staticmethod(work)
    estimate_seconds, memory_bytes = staticmethod(estimate_seconds), staticmethod(memory_bytes)


KIND = BarrenPlateauKind()

# --------------------------------------------------------------------------- analysis


def gradient_variance(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Unbiased sample variance (ddof = 1) over independent draws: the study's variance sampler."""
    return np.var(np.asarray(values, dtype=np.float64), axis=axis, ddof=1)


@dataclass(frozen=True)
class Fit:
    """Least-squares line y = slope x + intercept, with R^2 and the slope's standard error."""

    slope: float
    intercept: float
    r2: float
    stderr: float


def _linear_fit(x: np.ndarray, y: np.ndarray) -> Fit:
    fit = linear_fits(x, y)  # the one least-squares line of the claims (study.judging.verdict)
    return Fit(float(fit.slope[0]), float(fit.intercept[0]), float(fit.r2[0]), float(fit.stderr[0]))


def fit_exponential(qubits: np.ndarray, var: np.ndarray) -> Fit:
    """log Var = slope * n + intercept (natural log); -slope is the exponential decay rate."""
    return _linear_fit(np.asarray(qubits, dtype=np.float64), np.log(var))


def fit_polynomial(qubits: np.ndarray, var: np.ndarray) -> Fit:
    """log Var = slope * log n + intercept: Var ~ n^slope."""
    return _linear_fit(np.log(np.asarray(qubits, dtype=np.float64)), np.log(var))


def _variance_curve(metrics: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(qubits, Var over agents of the gradient norm) from execute()'s metrics, or from given ``variance``."""
    qubits = np.asarray(metrics["qubits"])
    var = np.asarray(metrics["variance"]) if "variance" in metrics else gradient_variance(metrics["grad_norm"])
    return qubits, var


def analyse(metrics: Mapping[str, np.ndarray]) -> dict:
    """Var per n and both fits (None where fewer than 2 usable points), for a table or Fig. 8."""
    qubits, var = _variance_curve(metrics)
    ok = np.isfinite(var) & (var > 0)
    fits = {"exponential": None, "polynomial": None}
    if ok.sum() >= 2:
        fits = {"exponential": fit_exponential(qubits[ok], var[ok]), "polynomial": fit_polynomial(qubits[ok], var[ok])}
    return {"qubits": qubits, "variance": var, **fits}
