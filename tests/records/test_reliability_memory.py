"""Memory limits that hold: the process's own cgroup (v1 and v2), every per-episode and per-step array of a
DQN run, a plan that calibrates only what fits, bounded YAML input and sizes in human units."""
from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from study.base.config import from_dict
from study.pipeline.specs import RunSpec
from study.records import preflight
from study.records.preflight import PreflightError, available_memory, check_runs, fmt_bytes, memory_estimate
from study.trainers.dqn import DQNRunConfig

MiB, GiB = 1 << 20, 1 << 30
TESTS = Path(__file__).resolve().parents[1]


def fake_cgroup(tmp_path, monkeypatch, self_cgroup: str, files: dict[str, int | str]) -> None:
    """A /proc/self/cgroup and a cgroup tree under tmp_path, and the memory check pointed at them."""
    proc, sysfs = tmp_path / "proc", tmp_path / "cgroup"
    (proc / "self").mkdir(parents=True)
    (proc / "self" / "cgroup").write_text(self_cgroup)
    for rel, value in files.items():
        f = sysfs / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(f"{value}\n")
    monkeypatch.setattr(preflight, "PROC_ROOT", proc)
    monkeypatch.setattr(preflight, "CGROUP_ROOT", sysfs)


def test_cgroup_v2_limit_of_the_process_own_group_not_the_root(tmp_path, monkeypatch):
    fake_cgroup(tmp_path, monkeypatch, "0::/batch.slice/job-42.scope\n",
                {"cgroup.controllers": "cpu memory", "memory.current": 5 * GiB,  # the root: no memory.max
                 "batch.slice/job-42.scope/memory.max": 700 * MiB,
                 "batch.slice/job-42.scope/memory.current": 100 * MiB})
    assert available_memory("cpu") == pytest.approx(600 * MiB)


def test_cgroup_v2_limit_of_a_parent_group_binds_too(tmp_path, monkeypatch):
    fake_cgroup(tmp_path, monkeypatch, "0::/batch.slice/job-42.scope\n",
                {"batch.slice/memory.max": 1 * GiB, "batch.slice/memory.current": 900 * MiB,
                 "batch.slice/job-42.scope/memory.max": "max", "batch.slice/job-42.scope/memory.current": 50 * MiB})
    assert available_memory("cpu") == pytest.approx(124 * MiB)


def test_cgroup_v1_memory_controller_of_the_process(tmp_path, monkeypatch):
    fake_cgroup(tmp_path, monkeypatch, "12:cpu,cpuacct:/slurm/uid_0/job_7\n5:memory:/slurm/uid_0/job_7\n",
                {"memory/memory.limit_in_bytes": 9223372036854771712, "memory/memory.usage_in_bytes": 3 * GiB,
                 "memory/slurm/uid_0/job_7/memory.limit_in_bytes": 700 * MiB,
                 "memory/slurm/uid_0/job_7/memory.usage_in_bytes": 200 * MiB})
    assert available_memory("cpu") == pytest.approx(500 * MiB)


def test_no_cgroup_limit_leaves_the_machine_memory(tmp_path, monkeypatch):
    fake_cgroup(tmp_path, monkeypatch, "0::/\n", {"memory.current": 1 * GiB})
    free = available_memory("cpu")
    assert free is not None and free > 700 * MiB  # MemAvailable of this machine


def _big(n_qubits: int = 18, **dqn) -> DQNRunConfig:
    return from_dict(DQNRunConfig, {"agents": 1, "dqn": dqn,
                                    "model": {"family": "uqc_full", "n_qubits": n_qubits,
                                              "observables": ["Z0Z1", "Z2Z3"]}})


def test_run_over_the_cgroup_limit_is_refused_before_compute(tmp_path, monkeypatch):
    fake_cgroup(tmp_path, monkeypatch, "0::/job\n", {"job/memory.max": 700 * MiB, "job/memory.current": 0})
    cfg = _big()
    assert sum(memory_estimate("dqn", cfg).values()) > GiB
    with pytest.raises(PreflightError, match=r"needs about .* GiB .* but 700\.0 MiB of cpu memory is available"):
        check_runs([RunSpec("dqn", "CartPole-v0", {}, cfg)], tmp_path / "results")


BIG = {"kind": "dqn", "groups": {"CartPole-v0": {}}, "profiles": {"paper": {}},
       "defaults": {"agents": 1, "model": {"family": "uqc_full", "n_qubits": 18, "observables": ["Z0Z1", "Z2Z3"]}}}


def _never(*args, **kwargs):
    raise AssertionError("calibrated or computed a run that does not fit")


def test_plan_and_run_under_a_cgroup_limit_say_so_and_calibrate_nothing(tmp_path, monkeypatch, capsys):
    import study.trainers.dqn as dqn
    from study.cli import main

    fake_cgroup(tmp_path, monkeypatch, "0::/job\n", {"job/memory.max": 700 * MiB, "job/memory.current": 0})
    monkeypatch.setattr(dqn, "estimate_seconds", _never)
    monkeypatch.setattr(dqn, "execute", _never)
    (tmp_path / "big.yaml").write_text(yaml.safe_dump(BIG))
    assert main(["plan", str(tmp_path / "big.yaml"), "--results", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "exceeds free memory" in out and "700.0 MiB free" in out and "calibration failed" not in out
    assert main(["run", str(tmp_path / "big.yaml"), "--results", str(tmp_path / "r"), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "700.0 MiB of cpu memory is available" in err[0], err
    assert not (tmp_path / "r" / "dqn").exists()


def test_estimate_counts_every_per_episode_and_per_step_array():
    small, many = DQNRunConfig(agents=10), from_dict(DQNRunConfig, {"agents": 10, "dqn": {"episodes": 10**9}})
    parts = memory_estimate("dqn", many)
    # returns, lengths and epsilons: 8 bytes per agent and episode each
    assert parts["per-episode arrays"] >= 10 * 10**9 * 24
    # loss, train_env_step and four gradient norms per training step, up to 200 steps per CartPole episode
    assert parts["per-step arrays"] >= 10 * 10**9 * 200 * 6 * 8
    assert sum(memory_estimate("dqn", small).values()) < 2 * GiB  # the paper's settings still fit anywhere
    assert memory_estimate("dqn_shard", many) == parts  # a slice of agents is checked like its run


def test_a_billion_episodes_is_refused_before_compute(tmp_path, monkeypatch):
    fake_cgroup(tmp_path, monkeypatch, "0::/job\n", {"job/memory.max": 8 * GiB, "job/memory.current": 0})
    many = from_dict(DQNRunConfig, {"dqn": {"episodes": 1e9}})
    with pytest.raises(PreflightError, match=r"per-episode arrays .* but 8\.0 GiB of cpu memory"):
        check_runs([RunSpec("dqn", "CartPole-v0", {}, many)], tmp_path / "results")
    check_runs([RunSpec("dqn", "CartPole-v0", {}, DQNRunConfig())], tmp_path / "results")  # the default fits


@pytest.mark.parametrize("n, expected", [(0, "0 B"), (1536, "1.5 KiB"), (3 * GiB, "3.0 GiB"), (2**50, "1.0 PiB"),
                                         (2**70, "1.0 ZiB"), (2**80, "1.0 YiB")])
def test_sizes_in_human_units(n, expected):
    assert fmt_bytes(n) == expected


def test_a_size_beyond_any_unit_stays_short():
    for n in (2**1000 * 1185, 2**3000):
        text = fmt_bytes(n)
        assert len(text) < 16 and "e+" in text, text


def _cli(args, cwd, limit_bytes=None, timeout=120):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}

    def limit():
        if limit_bytes:
            resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    return subprocess.run([sys.executable, "-m", "study", *map(str, args)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout, preexec_fn=limit)


@pytest.mark.parametrize("n", [1000, 2000])
def test_a_thousand_qubits_is_one_readable_line(tmp_path, n, capsys):
    from study.cli import main

    (tmp_path / "big.yaml").write_text(yaml.safe_dump(BIG))
    args = [str(tmp_path / "big.yaml"), "--set", f"model.n_qubits={n}", "--results", str(tmp_path / "r")]
    assert main(["run", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs about" in err and len(err) < 300, err
    assert main(["plan", *args]) == 0
    out = capsys.readouterr().out
    assert "exceeds free memory" in out and max(len(line) for line in out.splitlines()) < 300, out


BOMB = """kind: dqn
description: &a9 [&a8 [&a7 [&a6 [&a5 [&a4 [&a3 [&a2 [&a1 [lol, lol, lol, lol, lol, lol, lol, lol, lol]
  , *a1, *a1, *a1, *a1, *a1, *a1, *a1, *a1], *a2, *a2, *a2, *a2, *a2, *a2, *a2, *a2], *a3, *a3, *a3, *a3, *a3, *a3,
  *a3, *a3], *a4, *a4, *a4, *a4, *a4, *a4, *a4, *a4], *a5, *a5, *a5, *a5, *a5, *a5, *a5, *a5], *a6, *a6, *a6, *a6,
  *a6, *a6, *a6, *a6], *a7, *a7, *a7, *a7, *a7, *a7, *a7, *a7], *a8, *a8, *a8, *a8, *a8, *a8, *a8, *a8]
groups: {CartPole-v0: {}}
profiles: {paper: {}}
"""


def test_a_yaml_alias_bomb_is_one_line(tmp_path):
    (tmp_path / "bomb.yaml").write_text(BOMB)
    p = _cli(["plan", "bomb.yaml"], tmp_path, limit_bytes=3 * GiB, timeout=30)  # bounded, should the check fail
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr[-500:]
    assert "bomb.yaml" in p.stderr and "aliases" in p.stderr and "line 2" in p.stderr, p.stderr


def test_a_huge_yaml_file_is_refused_unread(tmp_path):
    from study.pipeline.sweep import load_sweep
    from study.pipeline.sweep_file import SweepError

    big = tmp_path / "huge.yaml"
    with open(big, "w") as f:
        f.write("kind: dqn\ndescription: |\n")
        f.writelines("  " + "x" * 1000 + "\n" for _ in range(3000))
    with pytest.raises(SweepError, match=r"huge\.yaml: .*2\.9 MiB.* more than the 1\.0 MiB"):
        load_sweep(big, "paper")


def test_the_real_sweep_files_still_load_with_their_aliases():
    from study.pipeline.sweep import load_sweep

    root = Path(__file__).resolve().parents[2] / "params"
    for name in ("entanglement", "scaling_ablation"):  # both use anchors, aliases and merge keys
        assert len(load_sweep(root / f"{name}.yaml", "paper").runs) > 1
