"""One DQN training step and one greedy action: study's batched simulator vs PennyLane default.qubit.

Models: the Fig. 3 CartPole model (skolik_reuploading, n=4, L=5, batch 16,
Z0Z1/Z2Z3, skolik rescaling, both scalings trainable) for A = 1 and 10 agents,
the 12-qubit full-encoding UQC (batch 32, two half-Z observables, d = 4)
for A = 1, and the qubit-scaling study's 12-qubit models for A = 10: Acrobot (three Z groups, C > 1) and CartPole
(batch 16, C = 1), each step with its time over its own matmul time (the target is within 1.3x in ``fast``,
benchmarks/targets.py). Every study row runs in both arithmetics (``exact``, the reference bits, and ``fast``,
docs/performance.md#the-fast-arithmetic) against the same PennyLane time.
A training step is target forward on s' (no grad; with C = 1 the online parameters) + online forward + MSE
backward + AMSGrad step
(docs/study.md#s2, docs/study.md#s4). PennyLane runs one QNode per agent with parameter broadcasting over
the batch, backprop, and torch.optim.Adam(amsgrad=True). Times are medians after warm-up, reported per
agent-step. Both libraries run on torch, so one thread setting covers both:
``python -m benchmarks`` calls torch.set_num_threads(--threads, default 1) first,
and the result records the count in effect.
"""
from __future__ import annotations

import statistics
import time
from typing import Callable

import torch

from study.base.config import to_dict
from study.numerics.circuits.fast import ARITHMETICS
from study.numerics.gradients import loss_and_grads
from study.numerics.models import build_model
from study.numerics.optim import StackedAMSGrad
from study.validate import fig3_config

GAMMA = 0.99
LR = {"variational": 1e-3, "input_scaling": 1e-3, "output_scaling": 1e-1}  # docs/study.md#s2

CARTPOLE = to_dict(fig3_config("CartPole-v0").model)  # the Fig. 3 CartPole model, from params/
UQC12 = dict(
    family="uqc_full", n_qubits=12, n_layers=5, input_dim=4,
    observables=["Z0Z1Z2Z3Z4Z5", "Z6Z7Z8Z9Z10Z11"], rescaling="skolik",
)
# The qubit-scaling study's 12-qubit Acrobot model (params/qubit_scaling.yaml): three Z groups, no rescaling.
ACROBOT12 = dict(
    family="uqc_full", n_qubits=12, n_layers=5, input_dim=4,
    observables=["Z0Z1Z2Z3", "Z4Z5Z6Z7", "Z8Z9Z10Z11"], rescaling="expectation",
)
MATMULS = ("aten::bmm", "aten::mm", "aten::addmm", "aten::baddbmm")


def median_ms(fn: Callable[[], object], warmup: int = 3, min_repeats: int = 7, min_seconds: float = 1.5,
              max_repeats: int = 500, cuda: bool = False) -> float:
    """Median wall time of fn in milliseconds, after warm-up calls (``cuda``: each call waits for the GPU)."""
    sync = torch.cuda.synchronize if cuda else (lambda: None)
    for _ in range(warmup):
        fn()
    sync()
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < max_repeats and (len(times) < min_repeats or time.perf_counter() - start < min_seconds):
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def make_batch(cfg: dict, A: int, B: int, seed: int = 0, device: str = "cpu"):
    """A replay batch (s, a, r, s', done) per agent, observations like preprocessed CartPole states."""
    g = torch.Generator().manual_seed(seed)
    d, k = cfg["input_dim"], len(cfg["observables"])
    s = torch.atan(torch.randn((A, B, d), generator=g))
    s2 = torch.atan(torch.randn((A, B, d), generator=g))
    a = torch.randint(0, k, (A, B), generator=g)
    r = torch.ones((A, B))
    done = (torch.rand((A, B), generator=g) < 0.1).float()
    return tuple(t.to(device) for t in (s, a, r, s2, done))


# --------------------------------------------------------------------------- study


def study_case(cfg: dict, A: int, B: int, device: str = "cpu", arithmetic: str = "exact",
               c1: bool = False) -> tuple[Callable, Callable]:
    """(training step, greedy action) of A agents; ``c1``: the target network is the online one (C = 1)."""
    model = build_model(cfg, arithmetic)
    online = model.init_params(range(A), device)
    target = None if c1 else {k: v.clone() for k, v in online.items()}
    lrs = {name: LR[g] for g in model.trainable_groups() for name in model.groups()[g]}
    opt = StackedAMSGrad(online, lrs)
    batch = make_batch(cfg, A, B, device=device)
    mask = torch.ones(A, dtype=torch.bool, device=device)
    state = batch[0][:, :1]  # one state per agent

    def step():
        _, grads = loss_and_grads(model, online, target, batch, GAMMA)
        opt.step(online, grads, mask)

    @torch.no_grad()
    def act():
        return model(online, state).argmax(-1)

    return step, act


# --------------------------------------------------------------------------- PennyLane


def _pl_circuit(cfg: dict):
    """The default.qubit QNode of cfg (study.pennylane_ref), broadcasting over a batch of inputs."""
    from study.pennylane_ref import qnode

    return qnode(cfg["family"], cfg["n_qubits"], cfg["n_layers"], cfg.get("entanglement", True),
                 tuple(cfg["observables"]))


def pennylane_case(cfg: dict, A: int, B: int) -> tuple[Callable, Callable]:
    model = build_model(cfg)  # only for initial parameters and group names
    init = model.init_params(range(A))
    batch = make_batch(cfg, A, B)
    agents = []
    for k in range(A):
        online = {n: init[n][k].clone().requires_grad_(True) for n in init}
        target = {n: v.detach().clone() for n, v in online.items()}
        groups = [{"params": [online[n] for n in model.groups()[g]], "lr": LR[g]} for g in model.trainable_groups()]
        agents.append((_pl_circuit(cfg), online, target, torch.optim.Adam(groups, amsgrad=True)))

    def q_values(circuit, p, s):
        e = torch.stack(circuit(p, s), dim=-1)
        f = (e + 1) / 2 if cfg["rescaling"] == "skolik" else e
        return p["w_out"] * f

    def step():
        for k, (circuit, online, target, opt) in enumerate(agents):
            s, a, r, s2, done = (t[k] for t in batch)
            with torch.no_grad():
                y = r + GAMMA * q_values(circuit, target, s2).max(-1).values * (1 - done)
            q = q_values(circuit, online, s).gather(-1, a[:, None]).squeeze(-1)
            loss = ((y - q) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()

    @torch.no_grad()
    def act():
        return [q_values(circuit, online, batch[0][k, 0]).argmax(-1)
                for k, (circuit, online, _, _) in enumerate(agents)]

    return step, act


def matmul_share(step: Callable[[], object], steps: int = 3) -> dict:
    """One step's wall time over the time of its own matmuls (torch.profiler self time of bmm/mm), in situ."""
    from torch.profiler import ProfilerActivity, profile

    step()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        wall = (time.perf_counter() - t0) / steps
    mm = sum(e.self_cpu_time_total for e in prof.key_averages() if e.key in MATMULS) / 1e6 / steps
    return dict(step_ms=round(1e3 * wall, 1), matmul_ms=round(1e3 * mm, 1), step_over_matmul=round(wall / mm, 2))


# --------------------------------------------------------------------------- run


# (name, model, agents, batch, agents in the PennyLane peer, C = 1): the peer runs one QNode per agent in a loop, so
# its per-agent time does not depend on how many it loops over; the 12-qubit 10-agent cases time it on one. The
# qubit-scaling study's 12-qubit CartPole runs have C = 1 (params/qubit_scaling.yaml): its step is the last case.
CASES = [("cartpole_4q", CARTPOLE, 1, 16, 1, False), ("cartpole_4q", CARTPOLE, 10, 16, 10, False),
         ("uqc_12q", UQC12, 1, 32, 1, False), ("acrobot_12q", ACROBOT12, 10, 32, 1, False),
         ("cartpole_12q_c1", UQC12, 10, 16, 1, True)]
SHARES = [case for case in CASES if case[0] in ("acrobot_12q", "cartpole_12q_c1")]  # the 12-qubit stacks


def run() -> dict:
    rows = []
    for name, cfg, A, B, peer, c1 in CASES:
        for what, idx in (("train_step", 0), ("greedy_action", 1)):
            theirs = median_ms(pennylane_case(cfg, peer, B)[idx], min_repeats=5, min_seconds=1.0) / peer
            for arithmetic in ARITHMETICS:
                ours = median_ms(study_case(cfg, A, B, arithmetic=arithmetic, c1=c1)[idx]) / A
                rows.append(
                    dict(case=name, op=what, arithmetic=arithmetic, agents=A, batch=B if idx == 0 else 1,
                         study_ms=round(ours, 4), pennylane_ms=round(theirs, 3), speedup=round(theirs / ours, 1))
                )
    shares = [dict(case=name, arithmetic=arithmetic, agents=A, batch=B,
                   **matmul_share(study_case(cfg, A, B, arithmetic=arithmetic, c1=c1)[0]))
              for name, cfg, A, B, _, c1 in SHARES for arithmetic in ARITHMETICS]
    return {"unit": "ms per agent-step (median)", "torch_threads": torch.get_num_threads(), "rows": rows,
            "matmul_share": shares}
