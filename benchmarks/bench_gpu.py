"""The same work on the CPU (one thread) and on CUDA: a training step and the whole DQN loop.

A training step of the Fig. 3 CartPole model (n=4, A=10, batch 16) and of the qubit-scaling study's
12-qubit Acrobot model (A=10, batch 32), as in bench_circuits; and the whole DQN loop of one
qubit-scaling slice, 12-qubit CartPole with 10 agents for a few episodes (the runs that `--device auto`
is for). On a machine without CUDA the CUDA columns are empty, so the record says which device, if
any, produced them (``meta.cuda``). ``make gpu-check`` runs this after the CUDA tests.
"""
from __future__ import annotations

from dataclasses import replace

import torch

from .bench_circuits import ACROBOT12, CARTPOLE, median_ms, study_case
from .bench_dqn import QUBIT_SCALING_EPISODES, qubit_scaling_rate, qubit_scaling_slice


def _devices() -> list[str]:
    return ["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"]


def slice_rate(device: str) -> float:
    """Agent-steps per second of the qubit-scaling slice on ``device`` (after a one-episode warm-up)."""
    return qubit_scaling_rate(replace(qubit_scaling_slice(), device=device))


def run() -> dict:
    rows = []
    for name, cfg, A, B in (("cartpole_4q", CARTPOLE, 10, 16), ("acrobot_12q", ACROBOT12, 10, 32)):
        ms = {d: median_ms(study_case(cfg, A, B, d)[0], cuda=d == "cuda") / A for d in _devices()}
        rows.append(dict(case=name, op="train_step", agents=A, batch=B, cpu_ms=round(ms["cpu"], 4),
                         cuda_ms=round(ms["cuda"], 4) if "cuda" in ms else None,
                         cuda_speedup=round(ms["cpu"] / ms["cuda"], 2) if "cuda" in ms else None))
    rate, sliced = {d: slice_rate(d) for d in _devices()}, qubit_scaling_slice()
    rows.append(dict(case="qubit_scaling CartPole n=12 slice", op=f"DQN loop, {QUBIT_SCALING_EPISODES} episodes",
                     agents=sliced.agents, batch=sliced.dqn.batch_size,
                     cpu_agent_steps_per_s=round(rate["cpu"], 1),
                     cuda_agent_steps_per_s=round(rate["cuda"], 1) if "cuda" in rate else None))
    return {"unit": "ms per agent-step (median) / agent-steps per second", "rows": rows,
            "cuda_device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None}
