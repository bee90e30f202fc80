"""The learning check and the benchmarks take the Fig. 4 configurations from params/."""
from __future__ import annotations

import numpy as np

from study import validate
from study.config import from_dict
from study.identity import config_hash
from study.trainers.dqn import DQNRunConfig

WRITTEN_OUT = {  # what validate.py used to spell out: the stored learning check keeps its hash
    "env": "CartPole-v0", "agents": 10, "seed": 0,
    "dqn": {"episodes": 300, "batch_size": 16, "update_every": 1, "target_every": 1, "buffer_size": 10000},
    "model": {"family": "skolik_reuploading", "n_qubits": 4, "n_layers": 5, "observables": ["Z0Z1", "Z2Z3"],
              "rescaling": "skolik", "input_scaling": True, "output_scaling": True},
}


def test_fig4_config_comes_from_params_unchanged():
    c = validate.fig4_config("CartPole-v0", validate.CHECK_EPISODES)
    assert config_hash("dqn", c) == config_hash("dqn", from_dict(DQNRunConfig, WRITTEN_OUT))
    acrobot = validate.fig4_config("Acrobot-v1", episodes=2, agents=3)
    assert (acrobot.agents, acrobot.dqn.episodes, acrobot.dqn.target_every) == (3, 2, 250)


def test_learning_report_blocks_and_solves():
    returns = np.array([[10.0, 20.0, 200.0], [30.0, 40.0, 100.0]])
    text = validate.learning_report(returns, np.array([2, -1]), every=2)
    assert "1-2" in text and "25.0" in text and "solved: 1/2 agents within 3 episodes (median solve episode 3)" in text
