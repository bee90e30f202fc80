"""Command line (in subprocesses): plan, run, and one-line errors with exit status 2."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

TESTS = Path(__file__).resolve().parents[1]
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
    (tmp_path / "params" / "toy_cli.yaml.bin").write_bytes(b"\x00\xff\xfe")  # not text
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


def test_only_runs_the_named_axis_values_under_their_full_sweep_hashes(tmp_path, sweep_file):
    run = cli(["run", sweep_file, "--workers", "0", "--only", "family=momentum", "--no-progress"], tmp_path)
    assert run.returncode == 0 and "1 runs, 0 cached, 1 computed" in run.stdout, (run.stdout, run.stderr)
    plan = cli(["plan", sweep_file], tmp_path)
    assert "3 runs (1 cached)" in plan.stdout  # the selected run is the full sweep's own entry
    only = cli(["plan", sweep_file, "--only", "group=Plane-v0"], tmp_path)
    assert "1 runs (0 cached)" in only.stdout and "Line-v0" not in only.stdout
    both = cli(["plan", sweep_file, "--only", "family=sgd", "--only", "family=momentum"], tmp_path)
    assert "2 runs (1 cached)" in both.stdout and "Plane-v0" not in both.stdout  # one axis' values add up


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
        (["run", "{f}", "--set", "model.lr=.inf"], ["model.lr=inf", "finite"]),
        (["run", "{f}", "--set", "model.lr=.nan"], ["model.lr=nan", "finite"]),
        (["plan", "{f}", "--set", "model.lr=-.inf"], ["model.lr=-inf", "finite"]),
        (["run", "{f}", "--set", "env.steps=[1,"], ["env.steps", "not valid YAML", "line 1 column"]),
        (["run", "{f}", "--scheduler", "localhost:notaport"], ["localhost:notaport", "port 'notaport'"]),
        (["validate", "--episodes", "0"], ["--episodes 0", "must be 1 or more"]),
        (["run", "{f}", "--scheduler", "tcp://127.0.0.1:1"], ["cannot reach 127.0.0.1:1"]),
        (["run", "{f}", "--results", "/proc/study-results"], ["/proc/study-results", "not writable"]),
        (["store", "check", "--results", "{f}"], ["store"]),
        (["plan", "{f}", "--workers", "-3"], ["--workers -3"]),
        (["run", "{f}.bin"], ["cannot be read as text"]),
        (["run", "{f}", "--only", "famly=sgd"], ["--only famly", "its axes are family, group"]),
        (["run", "{f}", "--only", "family=sgd,adam"], ["--only family=adam", "no run of toy_cli has it",
                                                      "family is one of sgd, momentum"]),
        (["run", "{f}", "--only", "family=sgd", "--only", "group=Plane-v0"], ["no run of toy_cli matches"]),
        (["run", "{f}", "--only", "family"], ["expected AXIS=V1,V2"]),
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


def test_output_piped_into_a_closed_reader_ends_quietly(tmp_path, sweep_file):
    """`python -m study plan ... | head -1`: no BrokenPipeError line, exit status 128 + SIGPIPE."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", BOOT, "plan", str(sweep_file)], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader goes away before the command writes anything
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141 and err == "", err


def test_yaml_syntax_error_keeps_line_and_column(tmp_path):
    (tmp_path / "broken.yaml").write_text("kind: toy\ngroups:\n  a: {set: [1, 2}\n")
    p = cli(["plan", "broken.yaml"], tmp_path)
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert "not valid YAML: line 3 column" in p.stderr


def test_debug_keeps_the_traceback(tmp_path, sweep_file):
    p = cli(["run", sweep_file, "--set", "agents=two", "--debug"], tmp_path)
    assert p.returncode != 0 and "Traceback" in p.stderr and "SweepError" in p.stderr


@pytest.mark.parametrize("workers", ["0", "2"])
def test_exception_inside_a_run_is_one_line_per_run(tmp_path, sweep_file, monkeypatch, workers):
    monkeypatch.setenv("STUDY_TOY_FAIL", "execute:boom\nsecond line")
    p = cli(["run", sweep_file, "--workers", workers, "--no-progress"], tmp_path)
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.strip().splitlines()
    assert lines[0].startswith("python -m study run: 3 of 3 runs failed") and len(lines) == 4, lines
    assert all(line.endswith("RuntimeError: boom second line") for line in lines[1:]), lines
    debug = cli(["run", sweep_file, "--workers", workers, "--no-progress", "--debug"], tmp_path)
    assert "Traceback" in debug.stderr and "boom" in debug.stderr


def test_plan_shows_memory_and_says_why_an_estimate_is_missing(tmp_path, sweep_file, monkeypatch):
    plan = cli(["plan", sweep_file], tmp_path)
    assert "memory" in plan.stdout.splitlines()[1]
    monkeypatch.setenv("STUDY_TOY_FAIL", "estimate:calibration exploded")
    plan = cli(["plan", sweep_file], tmp_path)
    assert plan.returncode == 0, plan.stderr
    assert "estimate: not available (its calibration failed: RuntimeError: calibration exploded)" in plan.stdout


BIG_DQN = {"kind": "dqn", "groups": {"CartPole-v0": {}}, "profiles": {"paper": {}},
           "defaults": {"agents": 1, "model": {"family": "uqc_full", "n_qubits": 40, "observables": ["Z0Z1", "Z2Z3"]}}}


@pytest.mark.parametrize("overrides, parts", [
    ([], ["needs about", "PiB", "state vectors"]),
    (["--set", "model.n_qubits=4", "--set", "dqn.buffer_size=100000000000"], ["replay buffer", "TiB"]),
    (["--set", "model.n_qubits=4", "--set", "dqn.buffer_size=1e11"], ["replay buffer", "TiB"]),
])
def test_run_too_big_for_memory_is_one_line_naming_the_estimate(tmp_path, overrides, parts):
    (tmp_path / "big.yaml").write_text(yaml.safe_dump(BIG_DQN))
    plan = cli(["plan", "big.yaml", *overrides], tmp_path, boot=False)
    assert plan.returncode == 0 and "exceeds free memory" in plan.stdout, plan.stdout + plan.stderr
    run = cli(["run", "big.yaml", *overrides], tmp_path, boot=False)
    assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
    assert all(x in run.stderr for x in parts + ["of cpu memory is available"]), run.stderr
    assert not (tmp_path / "results").exists()


@pytest.mark.parametrize("sweep", ["barren_plateau", "supervised", "target_period"])
def test_missing_cuda_is_one_line_before_compute_for_every_kind(tmp_path, sweep):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    params = Path(__file__).resolve().parents[2] / "params" / f"{sweep}.yaml"
    run = cli(["run", params, "--profile", "quick", "--device", "cuda"], tmp_path, boot=False)
    assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
    assert "device='cuda': CUDA is not available" in run.stderr
    assert not (tmp_path / "results").exists()


def test_damaged_result_is_recomputed_and_store_check_repairs(tmp_path, sweep_file):
    assert cli(["run", sweep_file, "--workers", "0", "--no-progress"], tmp_path).returncode == 0
    first, second, _ = sorted((tmp_path / "results" / "toy").iterdir())
    (first / "metrics.npz").write_bytes(b"")
    (second / "config.json").write_text("garbage")
    check = cli(["store", "check"], tmp_path)
    assert check.returncode == 1 and "Traceback" not in check.stderr
    assert "1 intact, 2 damaged" in check.stdout and "--repair" in check.stdout
    (tmp_path / "results" / "toy" / ".tmp-dead-1-2").mkdir()
    os.utime(tmp_path / "results" / "toy" / ".tmp-dead-1-2", (0, 0))
    run = cli(["run", sweep_file, "--workers", "0", "--no-progress"], tmp_path)
    assert run.returncode == 0, run.stderr
    warnings = [line for line in run.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 2 and "3 runs, 1 cached, 2 computed" in run.stdout
    assert not (tmp_path / "results" / "toy" / ".tmp-dead-1-2").exists()  # stale temp dir cleaned
    (first / "metrics.npz").write_bytes(b"PK")
    repair = cli(["store", "check", "--repair"], tmp_path)
    assert repair.returncode == 0 and "(moved aside)" in repair.stdout
    assert cli(["store", "check"], tmp_path).stdout.strip().startswith("2 intact, 0 damaged")


def _descendants(pid):
    kids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                ppid = int(open(f"/proc/{d}/stat").read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError):
                continue
            if ppid == pid:
                kids += [int(d), *_descendants(int(d))]
    return kids


def _alive(pid):
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux /proc")
def test_sigterm_is_handled_like_ctrl_c(tmp_path, sweep_file):
    import signal
    import time

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", BOOT, "run", str(sweep_file), "--workers", "1",
                             "--set", "sleep=0.05", "--set", "env.steps=400"],
                            cwd=tmp_path, env=env, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    buf = ""
    while "/400" not in buf and time.time() < deadline:
        buf += proc.stderr.read(1)  # a worker's progress bar: the pool is computing
    kids = _descendants(proc.pid)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err
    said = r"terminated \(0 of (\d+) runs stored; a rerun starts the other \1 from the beginning\)$"
    assert "Traceback" not in err and re.search(said, err.strip().splitlines()[-1]), err
    deadline = time.time() + 5
    while any(_alive(k) for k in kids) and time.time() < deadline:
        time.sleep(0.1)
    assert not [k for k in kids if _alive(k)]


def test_failing_notebook_cell_is_one_line_naming_notebook_and_cell():
    papermill = pytest.importorskip("papermill")
    from study.base.errors import notebook_failure, one_line

    e = papermill.exceptions.PapermillExecutionError(
        cell_index=5, exec_count=4, source="x = 1 / 0", ename="ZeroDivisionError",
        evalue="\x1b[31mdivision by zero\x1b[0m\nmore", traceback=["\x1b[31mTraceback ...", "line 1"])
    assert one_line(e) == "cell 4: ZeroDivisionError: division by zero more"
    assert notebook_failure(e, "target_period") == "target_period cell 4: ZeroDivisionError: division by zero more"
    assert notebook_failure(ValueError("x")) is None
    read_only = OSError(30, "Read-only file system", "/mnt/results")
    assert one_line(read_only) == "OSError: Read-only file system: /mnt/results"


def test_unknown_environment_names_the_env_key(tmp_path):
    params = Path(__file__).resolve().parents[2] / "params" / "target_period.yaml"
    run = cli(["plan", params, "--profile", "quick", "--set", "env=Cube-v0"], tmp_path, boot=False)
    assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
    assert "env='Cube-v0': unsupported environment" in run.stderr and "env.id" not in run.stderr
