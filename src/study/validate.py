"""Learning check (`make validate`): does the DQN learn CartPole as the authors' agents did?

Ten agents of the Fig. 3 CartPole model (Skolik re-uploading, n = 4, L = 5, both scalings
trainable, exactly as params/scaling_ablation.yaml runs it at paper settings) for 300 episodes.
The authors' thesis curves reach a 10-agent mean return near 190 by about episode 150.
"""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from .base.paths import project_root
from .pipeline.executors import Execution, run_sweep
from .pipeline.specs import RunSpec
from .pipeline.sweep import load_sweep
from .records import digest
from .trainers.dqn import DQNRunConfig
from .verify import first_difference, same_machine

FIG3_PARAMS = "params/scaling_ablation.yaml"  # the Fig. 3 configurations, relative to the project root
CHECK_EPISODES = 300
# The same configuration is target_period's C = 1 reference run: its committed digest is what a check matches.
REFERENCE_KEY, REFERENCE_DIR = "aadf06a6f00c31ae", "reports/paper/digests"


def fig3_config(env: str = "CartPole-v0", episodes: int | None = None, agents: int | None = None) -> DQNRunConfig:
    """The Fig. 3 re-uploading model with both scalings trainable on ``env``, from the paper profile
    of params/scaling_ablation.yaml (the one place it is written); episodes and agents may be replaced."""
    sweep = load_sweep(project_root() / FIG3_PARAMS, "paper")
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


def reference_report() -> str:
    """The learning report of the committed reference digest of the learning check (README quotes it)."""
    ref = digest.load(project_root() / REFERENCE_DIR / f"{REFERENCE_KEY}.npz")
    return learning_report(ref["returns"], ref["solved_episode"])


def compare_with_reference(returns: np.ndarray) -> str:
    """One line: do these returns equal the committed reference digest's, bit for bit, over their episodes?"""
    folder = project_root() / REFERENCE_DIR
    ref = digest.load(folder / f"{REFERENCE_KEY}.npz")["returns"]
    K = min(returns.shape[1], ref.shape[1])
    first = first_difference(returns[:, :K], ref[:, :K])
    over = "" if K == ref.shape[1] else f" over its first {K} episodes"
    head = f"matches the committed reference digest {REFERENCE_KEY}{over}: "
    if first is None:
        return head + "yes"
    why = same_machine(json.loads((folder / f"{REFERENCE_KEY}.json").read_text()).get("meta", {}))
    where = f"no, the returns differ from episode {first + 1}"
    return head + where + (f" (the reference ran on another machine: {'; '.join(why)}; make verify compares "
                           "statistically)" if why else "")


def validate(store_root: str = "results", episodes: int | None = None, device: str = "cpu") -> str:
    """Train (or load from the store) the learning-check configuration; its report, the reference digest's,
    and whether they match."""
    config = replace(fig3_config("CartPole-v0", episodes or CHECK_EPISODES), device=device)
    spec = RunSpec(kind="dqn", group="CartPole-v0", tags={"check": "learning"}, config=config)
    (result,) = run_sweep([spec], store_root, Execution(workers=0))
    returns = np.asarray(result.metrics["returns"])
    return "\n".join([learning_report(returns, result.metrics["solved_episode"]), "",
                      f"the committed reference digest {REFERENCE_KEY} ({REFERENCE_DIR}/):", reference_report(), "",
                      compare_with_reference(returns)])
