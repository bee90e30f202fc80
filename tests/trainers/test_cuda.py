"""Every run kind on CUDA gives the CPU's numbers (complex128), and ``--device auto`` measures on a real GPU.

These run only where torch sees CUDA (``make gpu-check``); elsewhere they are skipped, and
test_dqn_device.py checks the one-line refusal instead.
"""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from study.pipeline.sweep import load_sweep
from study.records import devices
from study.records.kinds import kind

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA on this machine")
PARAMS = Path(__file__).resolve().parents[2] / "params"


def smoke_config(notebook: str, **changes):
    """The first smoke-profile run of a notebook, in complex128, with ``changes``."""
    config = load_sweep(PARAMS / f"{notebook}.yaml", "smoke").runs[0].config
    if hasattr(config, "model"):
        return replace(config, model=replace(config.model, precision="complex128"), **changes)
    return replace(config, precision="complex128", **changes)


def both(name: str, config) -> tuple[dict, dict]:
    """The run's numeric metrics (timings left out) on the CPU and on CUDA."""
    execute = kind(name).execute
    out = []
    for device in ("cpu", "cuda"):
        metrics = execute(replace(config, device=device))
        out.append({k: np.asarray(v) for k, v in metrics.items()
                    if "seconds" not in k and np.issubdtype(np.asarray(v).dtype, np.number)})
    assert out[0].keys() == out[1].keys() and out[0]
    return out[0], out[1]


def test_barren_plateau_gradients_on_cuda_equal_the_cpu():
    cpu, gpu = both("barren_plateau", smoke_config("barren_plateau"))
    for k in cpu:
        np.testing.assert_allclose(gpu[k], cpu[k], rtol=1e-9, atol=1e-12, err_msg=k)


def test_supervised_training_on_cuda_follows_the_cpu():
    cpu, gpu = both("supervised", smoke_config("supervised"))
    for k in cpu:
        np.testing.assert_allclose(gpu[k], cpu[k], rtol=1e-6, atol=1e-9, err_msg=k)


def test_dqn_on_cuda_follows_the_cpu_while_play_is_random():
    # Early actions are epsilon-random from each agent's own stream, so both devices store the same
    # transitions and their first updates differ only by rounding (complex128).
    cpu, gpu = both("dqn", smoke_config("target_period"))
    assert cpu["returns"].shape == gpu["returns"].shape
    first = slice(0, 20)
    np.testing.assert_allclose(gpu["loss"][:, first], cpu["loss"][:, first], rtol=1e-8, atol=1e-12)
    assert np.isfinite(gpu["returns"]).all()


def test_auto_measures_both_devices_on_a_real_gpu(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    sweep = load_sweep(PARAMS / "qubit_scaling.yaml", "smoke", {"device": "auto"})
    assert {s.config.device for s in sweep.runs} <= {"cpu", "cuda"}
    assert torch.cuda.get_device_name(0) in sweep.note
    saved = json.loads(devices.cache_path().read_text())
    assert len(next(iter(saved.values()))) == len(sweep.runs)
