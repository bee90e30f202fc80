"""``--device auto``: CPU without CUDA; with CUDA the faster device by a margin, remembered per machine."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from study.pipeline.sweep import load_sweep
from study.records import devices
from study.records.identity import config_hash
from study.trainers import dqn

PARAMS = Path(__file__).resolve().parents[2] / "params"


def test_auto_without_cuda_is_the_cpu_with_the_same_hashes():
    auto = load_sweep(PARAMS / "qubit_scaling.yaml", "smoke", {"device": "auto"})
    if "no CUDA here" not in auto.note:
        pytest.skip("this machine has CUDA")
    cpu = load_sweep(PARAMS / "qubit_scaling.yaml", "smoke", {"device": "cpu"})
    assert [s.config for s in auto.runs] == [s.config for s in cpu.runs]
    assert [config_hash(s.kind, s.config) for s in auto.runs] == [config_hash(s.kind, s.config) for s in cpu.runs]
    assert auto.overrides["device"] == "auto"


def fake_estimate(config):
    """CUDA 3x faster from 8 qubits on, 10% faster below (within the margin: the CPU keeps those)."""
    cpu = 2.0 ** config.model.n_qubits
    if config.device == "cpu":
        return cpu
    return cpu / 3 if config.model.n_qubits >= 8 else cpu / 1.1


def test_auto_with_cuda_picks_the_faster_device_per_run_and_remembers(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(devices, "_machine", lambda: "Test GPU torch 0")
    monkeypatch.setattr(dqn, "estimate_seconds", fake_estimate)
    sweep = load_sweep(PARAMS / "qubit_scaling.yaml", "smoke", {"device": "cpu"})
    runs, note = devices.resolve(sweep.runs, cuda=True)
    chosen = {(s.config.env, s.config.model.n_qubits): s.config.device for s in runs}
    assert all(d == ("cuda" if n >= 8 else "cpu") for (_, n), d in chosen.items()), chosen
    assert any(d == "cuda" for d in chosen.values()) and any(d == "cpu" for d in chosen.values())
    on_cuda = sum(d == "cuda" for d in chosen.values())
    assert f"{on_cuda} runs on CUDA" in note and "Test GPU" in note
    saved = json.loads(devices.cache_path().read_text())["Test GPU torch 0"]
    assert len(saved) == len(runs)

    def no_timing(config):
        raise AssertionError("a remembered choice is not measured again")

    monkeypatch.setattr(dqn, "estimate_seconds", no_timing)
    again, _ = devices.resolve(sweep.runs, cuda=True)
    assert [s.config for s in again] == [s.config for s in runs]


def test_a_run_whose_cuda_calibration_fails_stays_on_the_cpu():
    def estimate(config):
        if config.device == "cuda":
            raise RuntimeError("CUDA out of memory")
        return 1.0

    sweep = load_sweep(PARAMS / "qubit_scaling.yaml", "smoke", {"device": "cpu"})
    assert devices.choose("dqn", sweep.runs[0].config, estimate, {}) == "cpu"


def test_auto_times_only_the_runs_only_selects(tmp_path, monkeypatch):
    import torch

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(devices, "_machine", lambda: "Test GPU torch 0")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    timed = []
    monkeypatch.setattr(dqn, "estimate_seconds", lambda config: timed.append(config.model.n_qubits) or 1.0)
    sweep = load_sweep(PARAMS / "qubit_scaling.yaml", "smoke", {"device": "auto"}, ["qubits=2"])
    assert {s.config.model.n_qubits for s in sweep.runs} == {2} and set(timed) == {2}
    assert f"0 runs on CUDA, {len(sweep.runs)} on the CPU" in sweep.note


def test_auto_in_the_sweep_file_is_resolved_per_run_like_the_override(tmp_path):
    import yaml

    data = yaml.safe_load((PARAMS / "qubit_scaling.yaml").read_text())
    data.setdefault("defaults", {})["device"] = "auto"
    path = tmp_path / "qubit_scaling.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    from_file = load_sweep(path, "smoke")
    from_override = load_sweep(PARAMS / "qubit_scaling.yaml", "smoke", {"device": "auto"})
    assert from_file.note.startswith("device auto:") and from_file.note == from_override.note
    assert [s.config for s in from_file.runs] == [s.config for s in from_override.runs]


def test_notebooks_say_where_device_auto_put_the_runs(capsys):
    from study.notebook import load

    sweep = load("target_period", "smoke", {"device": "auto"})
    assert sweep.note and sweep.note in capsys.readouterr().out


def test_a_choice_that_cannot_be_remembered_says_so(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))  # the cache's folder cannot be made, even as root
    monkeypatch.setattr(devices, "_machine", lambda: "Test GPU torch 0")
    monkeypatch.setattr(dqn, "estimate_seconds", fake_estimate)
    sweep = load_sweep(PARAMS / "qubit_scaling.yaml", "smoke", {"device": "cpu"})
    _, note = devices.resolve(sweep.runs[:1], cuda=True)
    assert "not remembered" in note and str(blocker) in note
