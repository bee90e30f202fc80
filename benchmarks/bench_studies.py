"""The two non-RL studies: study's batched simulator vs PennyLane default.qubit (torch, backprop).

- ``barren_plateau``: the 16-qubit first-step gradient of docs/study.md#s6 (local cost,
  L = 5, 1000 agents, one unique transition per agent, target = online): study
  runs all 1000 agents (complex64, the study default) and a 64-agent sample in
  complex128; PennyLane (complex128) runs one QNode broadcasting over a small
  group of agents' parameters, online forward + backward and target forward,
  and is extrapolated per agent to 1000 (it needs about 1 s per agent).
- ``supervised_epoch``: one docs/study.md#s8 epoch at 12 qubits, 10 models per family
  (12 AMSGrad steps of 32 + one of 16, then accuracy and MSE on all 500
  points). PennyLane trains one model, broadcasting over the batch, with
  torch.optim.Adam(amsgrad=True); its time per training step and per evaluated
  point is measured on a few steps and extrapolated to the full epoch.

Both PennyLane circuits are checked against study on the same parameters
(largest gradient-norm / output difference is reported). Timings are wall
seconds on this machine; the harness fixes torch's thread count for both.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from study.numerics.models import Model
from study.trainers import barren_plateau as bp
from study.trainers import supervised as sv
from study.trainers.dqn import grad_norms


def pl_qnode(family: str, n: int, L: int, observables: tuple[str, ...]):
    """default.qubit QNode of a docs/study.md#s1 circuit (study.pennylane_ref); angles may carry a broadcast dim."""
    from study.pennylane_ref import qnode

    return qnode(family, n, L, True, tuple(observables))


def _q(circuit, p, s):
    """Q = w_out (e + 1) / 2 (skolik rescaling) from a QNode's expectations: (..., actions)."""
    e = torch.stack([torch.as_tensor(v) for v in circuit(p, s)], dim=-1)
    return p["w_out"] * (e + 1) / 2


# --------------------------------------------------------------------------- barren plateau


def bench_barren_plateau(agents: int = 1000, n: int = 16, pl_agents: int = 4, check_agents: int = 64) -> dict:
    cfg = bp.BarrenPlateauConfig(qubits=(n,), agents=agents, cost="local")
    t0 = time.perf_counter()
    ours = bp.execute(cfg)
    study_s = time.perf_counter() - t0

    cfg128 = bp.BarrenPlateauConfig(qubits=(n,), agents=check_agents, cost="local", precision="complex128")
    t0 = time.perf_counter()
    ours128 = bp.execute(cfg128)
    study128_per_agent = (time.perf_counter() - t0) / check_agents

    # PennyLane: the same agents' parameters and transitions, pl_agents broadcast in one QNode call.
    mc = bp.model_config(cfg128, n)
    model = Model(mc)
    params = model.init_params(bp.param_seeds(cfg.seed, n, pl_agents))
    tr = bp.first_transitions(cfg.seed, pl_agents)
    circuit = pl_qnode("uqc_full", n, cfg.n_layers, mc.observables)
    s, s2 = (torch.as_tensor(tr[k], dtype=torch.float64) for k in ("s", "s2"))
    a, r, done = torch.as_tensor(tr["a"]), torch.as_tensor(tr["r"]), torch.as_tensor(tr["done"])
    t0 = time.perf_counter()
    leaves = {k: v.clone().requires_grad_(True) for k, v in params.items()}
    with torch.no_grad():
        y = r + cfg.gamma * _q(circuit, params, s2).max(-1).values * (1 - done)
    q = _q(circuit, leaves, s).gather(-1, a[:, None]).squeeze(-1)
    ((y - q) ** 2).sum().backward()
    pl_per_agent = (time.perf_counter() - t0) / pl_agents
    pl_norm = grad_norms(model, {k: v.grad for k, v in leaves.items()})["total"].numpy()
    diff = float(np.max(np.abs(pl_norm - ours128["grad_norm"][0, :pl_agents])))

    return {
        "work": f"first-step DQN gradient, n={n}, L=5, local cost, {agents} agents (unique transition each)",
        "study_s": round(study_s, 2),
        "study_complex128_s_per_agent": round(study128_per_agent, 4),
        "pennylane_s_per_agent": round(pl_per_agent, 3),
        "pennylane_s_extrapolated": round(pl_per_agent * agents, 1),
        "pennylane_scaled_down_to_agents": pl_agents,
        "speedup_complex64_default": round(pl_per_agent * agents / study_s, 1),
        "speedup_same_precision": round(pl_per_agent / study128_per_agent, 1),
        "max_abs_grad_norm_diff_vs_pennylane": diff,
        "study_var_grad_norm": float(bp.gradient_variance(ours["grad_norm"][0])),
    }


# --------------------------------------------------------------------------- supervised


def bench_supervised(n: int = 12, models: int = 10, pl_steps: int = 2, pl_eval: int = 64) -> list[dict]:
    rows = []
    cfg = sv.SupervisedConfig(qubits=(n,), models=models, epochs=1)
    data = sv.make_dataset(n, cfg.n_samples, cfg.validation_fraction, cfg.seed)
    steps, n_train = sv._steps_per_epoch(cfg)
    for family in cfg.families:
        t0 = time.perf_counter()
        sv.train(cfg, family, n, data)
        study_s = time.perf_counter() - t0

        mc = sv.model_config(cfg, family, n)
        model = Model(mc)
        params = model.init_params([0])
        p = {k: v[0].clone().to(torch.float64).requires_grad_(True) for k, v in params.items()}
        groups = [{"params": [p[k] for k in model.groups()[g]], "lr": getattr(cfg.lr, g)}
                  for g in model.trainable_groups()]
        opt = torch.optim.Adam(groups, amsgrad=True)
        circuit = pl_qnode(family, n, cfg.n_layers, mc.observables)
        x = torch.as_tensor(data.x_train, dtype=torch.float64)
        y = torch.as_tensor(data.y_train)

        # Same output as study on the same parameters (before any step).
        with torch.no_grad():
            ref_model = Model(dataclasses.replace(mc, precision="complex128"))
            ref = ref_model({k: v.detach()[None] for k, v in p.items()}, x[None, :8])[0]
            diff = float((_q(circuit, p, x[:8]) - ref).abs().max())

        sv.mse(_q(circuit, p, x[: cfg.batch_size])[None], y[None, : cfg.batch_size])[0].backward()  # warm-up
        opt.zero_grad()
        t0 = time.perf_counter()
        for i in range(pl_steps):
            xb, yb = x[i * cfg.batch_size : (i + 1) * cfg.batch_size], y[i * cfg.batch_size : (i + 1) * cfg.batch_size]
            loss = sv.mse(_q(circuit, p, xb)[None], yb[None])[0]
            opt.zero_grad()
            loss.backward()
            opt.step()
        per_step = (time.perf_counter() - t0) / pl_steps
        t0 = time.perf_counter()
        with torch.no_grad():
            _q(circuit, p, x[:pl_eval])
        per_point = (time.perf_counter() - t0) / pl_eval
        pl_epoch = models * (steps * per_step + cfg.n_samples * per_point)
        rows.append(dict(
            family=family, qubits=n, models=models, study_s=round(study_s, 2),
            pennylane_s_per_step=round(per_step, 3), pennylane_s_per_point=round(per_point, 5),
            pennylane_s_extrapolated=round(pl_epoch, 1), speedup=round(pl_epoch / study_s, 1),
            max_abs_q_diff=diff,
        ))
    return rows


def run() -> dict:
    return {
        "barren_plateau": bench_barren_plateau(),
        "supervised_epoch": bench_supervised(),
        "note": ("PennyLane is scaled down (barren plateau: 4 agents broadcast in one QNode; supervised: "
                 "1 model, 2 steps, 64 evaluated points) and extrapolated per agent / step / point; "
                 "study times are for the full work"),
    }
