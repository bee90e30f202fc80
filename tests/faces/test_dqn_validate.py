"""The learning check and the benchmarks take the Fig. 3 configurations from params/."""
from __future__ import annotations

import numpy as np

from study import validate
from study.base.config import from_dict
from study.records.identity import config_hash
from study.trainers.dqn import DQNRunConfig

WRITTEN_OUT = {  # the learning check's configuration spelled out: params/ give the same hash
    "env": "CartPole-v0", "agents": 10, "seed": 0,
    "dqn": {"episodes": 300, "batch_size": 16, "update_every": 1, "target_every": 1, "buffer_size": 10000},
    "model": {"family": "skolik_reuploading", "n_qubits": 4, "n_layers": 5, "observables": ["Z0Z1", "Z2Z3"],
              "rescaling": "skolik", "input_scaling": True, "output_scaling": True, "encoding": "linear"},
}


def test_fig3_config_comes_from_params_unchanged():
    c = validate.fig3_config("CartPole-v0", validate.CHECK_EPISODES)
    assert config_hash("dqn", c) == config_hash("dqn", from_dict(DQNRunConfig, WRITTEN_OUT))
    acrobot = validate.fig3_config("Acrobot-v1", episodes=2, agents=3)
    assert (acrobot.agents, acrobot.dqn.episodes, acrobot.dqn.target_every) == (3, 2, 250)


def test_learning_report_blocks_and_solves():
    returns = np.array([[10.0, 20.0, 200.0], [30.0, 40.0, 100.0]])
    text = validate.learning_report(returns, np.array([2, -1]), every=2)
    assert "1-2" in text and "25.0" in text and "solved: 1/2 agents within 3 episodes (median solve episode 3)" in text


def test_the_docs_quote_the_reference_digest():
    """The numbers docs/performance.md gives for `make validate` are the committed digest's, not a copy that can
    drift."""
    from study.base.paths import project_root

    page = (project_root() / "docs" / "performance.md").read_text()
    block = page.split("<!-- validate-reference -->\n```\n", 1)[1].split("\n```\n<!-- /validate-reference -->")[0]
    assert block == validate.reference_report()


def test_compare_with_reference_names_the_first_differing_episode():
    from study.base.paths import project_root
    from study.records import digest

    ref = digest.load(project_root() / validate.REFERENCE_DIR / f"{validate.REFERENCE_KEY}.npz")["returns"]
    assert validate.compare_with_reference(ref.copy()).endswith(": yes")
    bent = ref[:, :40].copy()
    bent[3, 17] += 1
    line = validate.compare_with_reference(bent)
    assert "over its first 40 episodes: no, the returns differ from episode 18" in line
