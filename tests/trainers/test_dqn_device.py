"""Every run kind stops up front, in one line, when asked for a device this machine lacks."""
from __future__ import annotations

import pytest
import torch

from study.base.config import ConfigError, from_dict
from study.trainers import barren_plateau, dqn, supervised

pytestmark = pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")


@pytest.mark.parametrize("module, config", [
    (dqn, {"agents": 1, "dqn": {"episodes": 1}, "model": {"n_layers": 1}}),
    (barren_plateau, {"qubits": [2], "agents": 2, "chunk": 2}),
    (supervised, {"qubits": [2], "models": 1, "epochs": 1}),
])
def test_cuda_missing_fails_in_one_line_before_compute(module, config):
    cls = {dqn: dqn.DQNRunConfig, barren_plateau: barren_plateau.BarrenPlateauConfig,
           supervised: supervised.SupervisedConfig}[module]
    cfg = from_dict(cls, {**config, "device": "cuda"})
    with pytest.raises(ConfigError, match=r"^device='cuda': CUDA is not available") as err:
        module.execute(cfg, None)
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="CUDA is not available"):
        module.estimate_seconds(cfg)  # the calibration too
