"""Learning check (`make validate`): does the DQN learn CartPole as the authors' agents did?

Ten agents of the Fig. 4 CartPole model (Skolik re-uploading, n = 4, L = 5,
both scalings trainable) for 300 episodes. The authors' thesis curves reach a
10-agent mean return near 190 by about episode 150.
"""
from __future__ import annotations

import numpy as np

from .config import from_dict
from .dqn import DQNRunConfig

FIG4_CARTPOLE = {
    "env": "CartPole-v0",
    "agents": 10,
    "seed": 0,
    "dqn": {"episodes": 300, "batch_size": 16, "update_every": 1, "target_every": 1, "buffer_size": 10000},
    "model": {"family": "skolik_reuploading", "n_qubits": 4, "n_layers": 5, "observables": ["Z0Z1", "Z2Z3"],
              "rescaling": "skolik", "input_scaling": True, "output_scaling": True},
}


def learning_report(returns: np.ndarray, solved_episode: np.ndarray, every: int = 50) -> str:
    """Mean return over agents of each block of ``every`` episodes, and how many agents solved."""
    lines = [f"{'episodes':>10}  {'mean return':>11}  {'best agent':>10}"]
    for start in range(0, returns.shape[1], every):
        block = returns[:, start : start + every]
        lines.append(f"{start + 1:>4}-{start + block.shape[1]:<5}  {np.nanmean(block):>11.1f}  {np.nanmean(block, 1).max():>10.1f}")
    solved = solved_episode[solved_episode >= 0]
    when = f" (median solve episode {int(np.median(solved)) + 1})" if len(solved) else ""
    lines.append(f"solved: {len(solved)}/{len(solved_episode)} agents within {returns.shape[1]} episodes{when}")
    return "\n".join(lines)


def validate(store_root: str = "results", episodes: int | None = None, device: str = "cpu") -> str:
    """Train (or load from the store) the learning-check configuration and return the report."""
    from .executors import run_sweep
    from .sweep import RunSpec

    raw = dict(FIG4_CARTPOLE, device=device)
    if episodes is not None:
        raw["dqn"] = dict(raw["dqn"], episodes=episodes)
    config = from_dict(DQNRunConfig, raw)
    spec = RunSpec(kind="dqn", group="CartPole-v0", tags={"check": "learning"}, config=config)
    (result,) = run_sweep([spec], store_root, workers=0)
    return learning_report(result.metrics["returns"], result.metrics["solved_episode"])
