"""Small input mishaps, each one line before compute: a bad STUDY_CHECKPOINT_SECONDS, ``--set KEY=null``, a YAML
key or profile given twice; and ``--workers 0`` keeps torch to the threads a sweep worker uses."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import toykind  # noqa: F401  (registers the toy kind in this process)
import yaml

from study.cli import main
from study.pipeline.executors import Execution, run_sweep
from study.pipeline.sweep import load_sweep
from study.pipeline.sweep_file import SweepError
from study.records.store import Store

TESTS = Path(__file__).resolve().parents[1]
BOOT = "import sys, toykind; from study.cli import main; sys.exit(main(sys.argv[1:]))"
SWEEP = {"kind": "toy", "description": "input test", "defaults": {"agents": 2, "env": {"steps": 10}},
         "groups": {"Line-v0": {"vary": {"model.family": ["sgd", "momentum"]}}}, "profiles": {"paper": {}}}


@pytest.fixture
def sweep_file(tmp_path):
    p = tmp_path / "toy_input.yaml"
    p.write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    return p


def cli(args, cwd, **env):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]), **env}
    return subprocess.run([sys.executable, "-c", BOOT, *map(str, args)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("value", ["abc", "-5", "nan", ""])
def test_bad_checkpoint_seconds_is_one_line_before_compute(tmp_path, sweep_file, value):
    p = cli(["run", sweep_file, "--workers", "0", "--no-progress"], tmp_path, STUDY_CHECKPOINT_SECONDS=value)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr
    assert f"STUDY_CHECKPOINT_SECONDS={value!r}" in p.stderr and "seconds" in p.stderr, p.stderr
    assert not (tmp_path / "results").exists()


def test_good_checkpoint_seconds_is_used(tmp_path, sweep_file, monkeypatch):
    from study.records import checkpoint

    p = cli(["run", sweep_file, "--workers", "0", "--no-progress"], tmp_path, STUDY_CHECKPOINT_SECONDS="2.5")
    assert p.returncode == 0, p.stderr
    monkeypatch.delenv("STUDY_CHECKPOINT_SECONDS", raising=False)
    assert checkpoint.interval_seconds() == checkpoint.Checkpoint(tmp_path / "c.pt").interval_s == 180.0
    monkeypatch.setenv("STUDY_CHECKPOINT_SECONDS", "2.5")
    assert checkpoint.interval_seconds() == checkpoint.Checkpoint(tmp_path / "c.pt").interval_s == 2.5


@pytest.mark.parametrize("item", ["agents=null", "agents=~", "model.lr=null"])
def test_set_to_null_is_refused_not_ignored(tmp_path, sweep_file, capsys, item):
    assert main(["run", str(sweep_file), "--set", item, "--results", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    key = item.split("=")[0]
    assert len(err) == 1 and f"--set {key}=" in err[0] and "a value" in err[0], err
    assert not (tmp_path / "r").exists()


def test_none_overrides_from_python_still_mean_not_given(sweep_file):
    assert load_sweep(sweep_file, "paper", {"device": None}).runs == load_sweep(sweep_file, "paper").runs


DUPLICATE_SEED = """kind: toy
defaults:
  agents: 2
  seed: 1
  env: {steps: 10}
  seed: 2
groups: {Line-v0: {}}
profiles: {paper: {}}
"""
DUPLICATE_PROFILE = """kind: toy
groups: {Line-v0: {}}
profiles:
  paper: {}
  quick: {defaults: {agents: 1}}
  quick: {defaults: {agents: 3}}
"""


@pytest.mark.parametrize("text, key, line", [(DUPLICATE_SEED, "seed", 6), (DUPLICATE_PROFILE, "quick", 6)])
def test_a_yaml_key_given_twice_is_refused_naming_it(tmp_path, capsys, text, key, line):
    p = tmp_path / "twice.yaml"
    p.write_text(text)
    with pytest.raises(SweepError, match=rf"twice\.yaml: not valid YAML: line {line} column \d+: key '{key}' "
                                         r"appears twice"):
        load_sweep(p, "paper")
    assert main(["plan", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"key '{key}' appears twice" in err[0], err


def test_a_key_twice_in_a_set_value_is_refused(tmp_path, sweep_file, capsys):
    assert main(["plan", str(sweep_file), "--set", "env={steps: 3, steps: 4}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "key 'steps' appears twice" in err[0], err


def test_merge_keys_may_still_be_overridden():
    root = Path(__file__).resolve().parents[2] / "params"
    text = "base: &b {a: 1, b: 2}\nrun:\n  <<: *b\n  b: 3\n"
    from study.pipeline.sweep_file import load_yaml

    assert load_yaml(text)["run"] == {"a": 1, "b": 3}
    assert len(load_sweep(root / "entanglement.yaml", "paper").runs) > 1  # merges, then overrides


def _threads_seen(config, progress=None):
    import torch

    metrics = toykind_execute(config, progress)
    metrics["torch_threads"] = __import__("numpy").array(torch.get_num_threads())
    return metrics


toykind_execute = toykind.execute


def test_workers_0_runs_torch_on_the_sweep_workers_thread_count_and_gives_it_back(tmp_path, sweep_file,
                                                                                   monkeypatch):
    import torch

    monkeypatch.setattr(toykind, "execute", _threads_seen)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        out = run_sweep(load_sweep(sweep_file, "paper"), Store(tmp_path), Execution(workers=0, progress=False))
        assert [int(r["torch_threads"]) for r in out] == [1, 1]
        assert all(r.meta["torch_threads"] == 1 and r.meta["executor"] == "serial" for r in out)
        assert torch.get_num_threads() == 2  # the caller's (a notebook's) setting is back
        out = run_sweep(load_sweep(sweep_file, "paper"), Store(tmp_path / "b"),
                        Execution(workers=0, progress=False, torch_threads=None))
        assert [int(r["torch_threads"]) for r in out] == [2, 2]  # None leaves it alone
    finally:
        torch.set_num_threads(before)
