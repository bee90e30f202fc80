"""Command line (in subprocesses): plan, run, and one-line errors with exit status 2."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

TESTS = Path(__file__).resolve().parent
# `python -m study` with the toy kind registered first
BOOT = "import sys, toykind; from study.cli import main; sys.exit(main(sys.argv[1:]))"

SWEEP = {
    "kind": "toy",
    "description": "cli test",
    "defaults": {"agents": 2, "env": {"steps": 20}},
    "groups": {
        "Line-v0": {"vary": {"model.family": ["sgd", "momentum"]}},
        "Plane-v0": {"set": {"env.id": "Plane-v0", "agents": 3}},
    },
    "profiles": {"paper": {}, "quick": {"defaults": {"env.steps": 5}, "only": ["Line-v0"]}},
}


def cli(args, cwd, boot=True):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-c", BOOT] if boot else [sys.executable, "-m", "study"]
    return subprocess.run(cmd + [str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=120)


@pytest.fixture
def sweep_file(tmp_path):
    (tmp_path / "params").mkdir()
    p = tmp_path / "params" / "toy_cli.yaml"
    p.write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    return p


def test_plan_then_run_then_cached(tmp_path, sweep_file):
    plan = cli(["plan", sweep_file, "--profile", "paper", "--workers", "2"], tmp_path)
    assert plan.returncode == 0, plan.stderr
    out = plan.stdout
    assert out.startswith("toy_cli (toy), profile paper: cli test")
    assert "family=sgd" in out and "family=momentum" in out and "Plane-v0" in out
    assert "3 runs (0 cached)" in out and "agents=7" in out and "agent_steps=140" in out
    assert "estimated wall time" in out and "on 2 local workers" in out

    run = cli(["run", "params/toy_cli.yaml", "--workers", "0", "--set", "seed=4", "--no-progress"], tmp_path)
    assert run.returncode == 0, run.stderr
    assert "3 runs, 0 cached, 3 computed" in run.stdout
    assert len(list((tmp_path / "results" / "toy").iterdir())) == 3

    again = cli(["run", sweep_file, "--set", "seed=4", "--no-progress"], tmp_path)
    assert again.returncode == 0 and "3 runs, 3 cached, 0 computed" in again.stdout
    plan = cli(["plan", sweep_file, "--set", "seed=4"], tmp_path)
    assert "3 runs (3 cached)" in plan.stdout and "all runs are in results" in plan.stdout
    assert sum(line.endswith("  cached") for line in plan.stdout.splitlines()) == 3


def test_run_on_local_pool_with_results_dir_and_device(tmp_path, sweep_file):
    run = cli(["run", sweep_file, "--profile", "quick", "--device", "cuda", "--workers", "2",
               "--results", tmp_path / "elsewhere"], tmp_path)
    assert run.returncode == 0, run.stderr
    assert "2 runs, 0 cached, 2 computed" in run.stdout
    assert "Line-v0 family=momentum" in run.stderr  # its progress bar
    configs = [yaml.safe_load((d / "config.json").read_text()) for d in (tmp_path / "elsewhere" / "toy").iterdir()]
    assert {c["config"]["device"] for c in configs} == {"cuda"}
    assert {c["config"]["env"]["steps"] for c in configs} == {5}


@pytest.mark.parametrize(
    "args, expected",
    [
        (["run", "{f}", "--set", "model.widht=2"], ["unknown key model.widht", "2"]),
        (["run", "{f}", "--set", "agents=two"], ["agents", "'two'"]),
        (["run", "{f}", "--set", "batch=-3"], ["batch=-3"]),
        (["run", "{f}", "--set", "env.id=Cube-v0"], ["env.id", "'Cube-v0'"]),
        (["run", "{f}", "--profile", "fast"], ["unknown profile 'fast'", "paper, quick"]),
        (["plan", "{f}", "--profile", "fast"], ["unknown profile 'fast'"]),
        (["run", "params/missing.yaml"], ["params/missing.yaml", "no such file"]),
        (["run", "{f}", "--set", "agents"], ["--set 'agents'", "KEY=VALUE"]),
        (["run", "{f}", "--device", "tpu"], ["--device", "'tpu'"]),
        (["run", "{f}", "--workers", "-1"], ["--workers -1"]),
        (["run", "{f}", "--workers", "many"], ["--workers", "'many'"]),
        (["run"], ["sweep"]),
    ],
)
def test_bad_input_fails_before_compute_with_one_line(tmp_path, sweep_file, args, expected):
    p = cli([a.format(f=sweep_file) for a in args], tmp_path)
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    for part in expected:
        assert part in lines[0], lines[0]
    assert not (tmp_path / "results").exists()  # nothing was computed


def test_python_m_study_entry_point(tmp_path):
    missing = cli(["plan", "params/nothere.yaml", "--profile", "quick"], tmp_path, boot=False)
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1
    assert "nothere.yaml" in missing.stderr and "no such file" in missing.stderr
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump({**SWEEP, "kind": "telepathy"}))
    bad = cli(["plan", "bad.yaml"], tmp_path, boot=False)
    assert bad.returncode == 2 and "kind='telepathy'" in bad.stderr and "dqn" in bad.stderr
    helped = cli(["--help"], tmp_path, boot=False)
    assert helped.returncode == 0 and "plan" in helped.stdout and "run" in helped.stdout
