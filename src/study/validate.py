"""Learning check (`make validate`): does the DQN learn CartPole as the authors' agents did?

Ten agents of the Fig. 4 CartPole model (Skolik re-uploading, n = 4, L = 5, both scalings
trainable, exactly as params/scaling_ablation.yaml runs it at paper settings) for 300 episodes.
The authors' thesis curves reach a 10-agent mean return near 190 by about episode 150.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .executors import run_sweep
from .paths import project_root
from .sweep import RunSpec, load_sweep
from .trainers.dqn import DQNRunConfig

FIG4_PARAMS = "params/scaling_ablation.yaml"  # the Fig. 4 configurations, relative to the project root
CHECK_EPISODES = 300


def fig4_config(env: str = "CartPole-v0", episodes: int | None = None, agents: int | None = None) -> DQNRunConfig:
    """The Fig. 4 re-uploading model with both scalings trainable on ``env``, from the paper profile
    of params/scaling_ablation.yaml (the one place it is written); episodes and agents may be replaced."""
    sweep = load_sweep(project_root() / FIG4_PARAMS, "paper")
    (config,) = [r.config for r in sweep.runs if r.config.env == env and r.config.model.family == "skolik_reuploading"
                 and r.config.model.input_scaling and r.config.model.output_scaling]
    dqn = replace(config.dqn, episodes=episodes) if episodes is not None else config.dqn
    return replace(config, dqn=dqn, agents=agents if agents is not None else config.agents)


def learning_report(returns: np.ndarray, solved_episode: np.ndarray, every: int = 50) -> str:
    """Mean return over agents of each block of ``every`` episodes, and how many agents solved."""
    lines = [f"{'episodes':>10}  {'mean return':>11}  {'best agent':>10}"]
    for start in range(0, returns.shape[1], every):
        block = returns[:, start : start + every]
        mean, best = np.nanmean(block), np.nanmean(block, 1).max()
        lines.append(f"{start + 1:>4}-{start + block.shape[1]:<5}  {mean:>11.1f}  {best:>10.1f}")
    solved = solved_episode[solved_episode >= 0]
    when = f" (median solve episode {int(np.median(solved)) + 1})" if len(solved) else ""
    lines.append(f"solved: {len(solved)}/{len(solved_episode)} agents within {returns.shape[1]} episodes{when}")
    return "\n".join(lines)


def validate(store_root: str = "results", episodes: int | None = None, device: str = "cpu") -> str:
    """Train (or load from the store) the learning-check configuration and return the report."""
    config = replace(fig4_config("CartPole-v0", episodes or CHECK_EPISODES), device=device)
    spec = RunSpec(kind="dqn", group="CartPole-v0", tags={"check": "learning"}, config=config)
    (result,) = run_sweep([spec], store_root, workers=0)
    return learning_report(result.metrics["returns"], result.metrics["solved_episode"])
