"""Executors: cache hits, serial/pool/Dask equality, progress, and workers dying mid-run."""
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import toykind  # the tests folder is on sys.path (conftest.py)
import yaml

from study.pipeline import tasks
from study.pipeline.backends import SweepRunError
from study.pipeline.executors import Execution, run_sweep
from study.pipeline.sweep import load_sweep
from study.records import store as store_mod
from study.records.store import Store

TESTS = str(Path(__file__).resolve().parents[1])  # handed to subprocesses for toykind

SWEEP = {
    "kind": "toy",
    "description": "executor test",
    "defaults": {"agents": 2, "sleep": 0.005, "env": {"steps": 40}},
    "groups": {
        "Line-v0": {"vary": {"model.family": ["sgd", "momentum"], "seed": [0, 1]}},
        "Plane-v0": {"set": {"env.id": "Plane-v0"}, "vary": {"model.lr": [0.01, 0.1]}},
    },
    "profiles": {"paper": {}},
}


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    p = tmp_path_factory.mktemp("params") / "exec_sweep.yaml"
    p.write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    return load_sweep(p, "paper")


@pytest.fixture(scope="module")
def local_results(sweep, tmp_path_factory):
    """The sweep computed once on the local process pool (the reference for the other backends)."""
    return run_sweep(sweep, Store(tmp_path_factory.mktemp("local")), Execution(workers=2, progress=False))


def assert_same(a, b):
    assert [r.key for r in a] == [r.key for r in b]
    for x, y in zip(a, b):
        assert set(x.metrics) == set(y.metrics) == {"loss", "weights", "target"}
        for k in x.metrics:
            np.testing.assert_array_equal(x[k], y[k])


def test_local_pool_computes_every_run_in_spec_order(sweep, local_results):
    assert len(local_results) == 6 and (local_results.cached, local_results.computed) == (0, 6)
    assert [r.config for r in local_results] == [s.config for s in sweep.runs]
    assert all(not r.cached and r.meta["executor"] == "local" and r.meta["torch_threads"] == 1
               for r in local_results)
    assert len({r.key for r in local_results}) == 6
    # different configs give different metrics (the kind really uses its config)
    assert not np.array_equal(local_results[0]["loss"], local_results[1]["loss"])


def test_serial_equals_local_and_cache_hit_computes_nothing(sweep, local_results, tmp_path, monkeypatch):
    store = Store(tmp_path)
    serial = run_sweep(sweep, store, Execution(workers=0, progress=False))
    assert (serial.cached, serial.computed) == (0, 6)
    assert all(r.meta["executor"] == "serial" for r in serial)
    assert_same(serial, local_results)

    def no_compute(config, progress=None):
        raise AssertionError("a cached run was recomputed")

    monkeypatch.setattr(toykind, "execute", no_compute)
    again = run_sweep(sweep, store, Execution(workers=0, progress=False))
    assert (again.cached, again.computed) == (6, 0) and all(r.cached for r in again)
    assert_same(again, serial)
    again = run_sweep(sweep, store, Execution(workers=2, progress=False))  # no pool is started for cached runs
    assert (again.cached, again.computed) == (6, 0)


def test_partly_cached_sweep_computes_only_the_missing_runs(sweep, local_results, tmp_path):
    store = Store(tmp_path)
    run_sweep(sweep.runs[:2], store, Execution(workers=0, progress=False))
    out = run_sweep(sweep, store, Execution(workers=2, progress=False))
    assert (out.cached, out.computed) == (2, 4)
    assert [r.cached for r in out] == [True, True, False, False, False, False]
    assert_same(out, local_results)


def test_duplicate_runs_are_computed_once(sweep, tmp_path):
    specs = [sweep.runs[0], sweep.runs[0]]
    out = run_sweep(specs, Store(tmp_path), Execution(workers=0, progress=False))
    assert out.computed == 1 and out[0].key == out[1].key


def test_progress_bars_carry_the_kinds_postfix(sweep, tmp_path, capsys):
    out = run_sweep(sweep.runs[:2], Store(tmp_path), Execution(workers=2, progress=True))
    captured = capsys.readouterr()
    assert "Line-v0 family=sgd seed=0" in captured.err and "Line-v0 family=sgd seed=1" in captured.err
    assert "loss=" in captured.err and "agent_steps_per_s=" in captured.err and "40/40" in captured.err
    assert "2 runs, 0 cached, 2 computed" in captured.out
    assert out.summary() in captured.out


def test_pool_worker_killed_mid_run_then_rerun_completes(sweep, local_results, tmp_path, monkeypatch):
    monkeypatch.setenv(toykind.CRASH_SEED_ENV, "1")  # the runs with seed 1 kill their worker, every time
    store = Store(tmp_path / "results")
    with pytest.raises(SweepRunError, match="rerun to complete"):
        run_sweep(sweep, store, Execution(workers=2, progress=False))
    partial = list(store.results())
    assert len(partial) == 4  # every other run went on
    by_key = {r.key: r for r in local_results}
    for r in partial:  # whatever was completed is whole and correct
        np.testing.assert_array_equal(r["loss"], by_key[r.key]["loss"])
    monkeypatch.delenv(toykind.CRASH_SEED_ENV)
    out = run_sweep(sweep, store, Execution(workers=2, progress=False))
    assert (out.cached, out.computed) == (len(partial), 6 - len(partial))
    assert_same(out, local_results)
    store.clean_temp(min_age_s=0)
    assert store.temp_dirs() == []


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A real two-process Dask cluster whose workers can import the toy kind and see the crash switch."""
    distributed = pytest.importorskip("distributed")
    crash = tmp_path_factory.mktemp("crash") / "crash-once"
    with pytest.MonkeyPatch.context() as env:  # a module-scoped fixture cannot take monkeypatch
        env.setenv("PYTHONPATH", os.pathsep.join(p for p in (TESTS, os.environ.get("PYTHONPATH")) if p))
        env.setenv(toykind.CRASH_ENV, str(crash))  # inert until the file exists
        with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                                      dashboard_address=None) as c:
            yield c, crash


def test_dask_equals_local(sweep, local_results, cluster, tmp_path):
    c, _ = cluster
    out = run_sweep(sweep, Store(tmp_path), Execution(scheduler=c.scheduler_address, progress=True))
    assert (out.cached, out.computed) == (0, 6)
    assert all(r.meta["executor"] == "dask" for r in out)
    assert len({r.meta["worker"] for r in out}) >= 1
    assert_same(out, local_results)


def test_dask_worker_killed_mid_run_leaves_nothing_corrupt(sweep, local_results, cluster, tmp_path):
    c, crash = cluster
    crash.touch()
    store = Store(tmp_path)
    out = run_sweep(sweep, store, Execution(scheduler=c.scheduler_address, progress=False))
    assert not crash.exists()  # one worker process died halfway through a run
    # Dask reran the lost run on a restarted worker; every result is whole and equals the local one
    assert (out.cached, out.computed) == (0, 6)
    assert_same(out, local_results)
    again = run_sweep(sweep, store, Execution(scheduler=c.scheduler_address, progress=False))
    assert (again.cached, again.computed) == (6, 0)


def test_serial_failure_is_one_line_per_run_and_keeps_the_other_runs(sweep, tmp_path, monkeypatch):
    real = toykind.execute

    def fails_on_momentum(config, progress=None):
        if config.model.family == "momentum":
            raise ValueError("bad momentum\nsecond line")
        return real(config, progress)

    monkeypatch.setattr(toykind, "execute", fails_on_momentum)
    store = Store(tmp_path)
    with pytest.raises(SweepRunError) as e:
        run_sweep(sweep, store, Execution(workers=0, progress=False))
    lines = str(e.value).splitlines()
    assert lines[0].startswith("2 of 6 runs failed") and len(lines) == 3
    assert lines[1] == "  Line-v0 family=momentum seed=0: ValueError: bad momentum second line"
    assert isinstance(e.value.__cause__, ValueError)  # the traceback --debug shows
    assert sorted(r.config.model.family for r in store.results()) == ["sgd"] * 4
    assert store.temp_dirs() == []


def test_diverged_run_fails_in_one_line_and_is_not_stored(sweep, tmp_path, monkeypatch):
    import pickle

    from study.base.errors import DivergedError

    def diverges(config, progress=None):
        raise DivergedError(7, "agent 0: loss nan, gradient norm nan")

    monkeypatch.setattr(toykind, "execute", diverges)
    store = Store(tmp_path)
    with pytest.raises(SweepRunError, match=r"family=sgd seed=0: diverged at step 7: agent 0: loss nan"):
        run_sweep(sweep.runs[:1], store, Execution(workers=0, progress=False))
    assert list(store.results()) == []
    again = pickle.loads(pickle.dumps(DivergedError(7, "x")))  # it crosses from pool and Dask workers
    assert (again.step, str(again)) == (7, str(DivergedError(7, "x")))


def test_real_dqn_run_that_diverges_stops_on_the_pool(tmp_path):
    from study.base.config import from_dict
    from study.pipeline.specs import RunSpec
    from study.trainers.dqn import DQNRunConfig

    huge = {"variational": 1e39, "input_scaling": 1e39, "output_scaling": 1e39}  # float32 parameters overflow
    cfg = from_dict(DQNRunConfig, {"agents": 1, "dqn": {"episodes": 3}, "lr": huge})
    with pytest.raises(SweepRunError, match=r"lr: diverged at step \d+: agent 0: loss nan"):
        run_sweep([RunSpec("dqn", "lr", {}, cfg)], Store(tmp_path), Execution(workers=1, progress=False))
    assert list(Store(tmp_path).results()) == []


@pytest.mark.parametrize("root", ["/proc/study-results", "/proc/self/status/results"])
def test_unwritable_results_folder_fails_before_any_compute(sweep, root, monkeypatch):
    from study.records.preflight import PreflightError

    monkeypatch.setattr(toykind, "execute", _no_compute)
    with pytest.raises(PreflightError, match=f"results folder '{root}' is not writable"):
        run_sweep(sweep, Store(root), Execution(workers=2, progress=False))


def _no_compute(config, progress=None):
    raise AssertionError("computed although a check should have failed first")


@pytest.mark.parametrize("address, why", [("localhost:notaport", "port 'notaport' is not a number"),
                                          ("tcp://localhost", "expected tcp://HOST:PORT"),
                                          ("http://localhost:8786", "unknown scheme 'http'"),
                                          ("tcp://127.0.0.1:1", "cannot reach 127.0.0.1:1")])
def test_bad_scheduler_fails_before_any_compute(sweep, tmp_path, monkeypatch, address, why):
    from study.records.preflight import PreflightError

    monkeypatch.setattr(toykind, "execute", _no_compute)
    with pytest.raises(PreflightError, match=why):
        run_sweep(sweep, Store(tmp_path), Execution(scheduler=address, progress=False))


def test_run_too_big_for_memory_fails_before_any_compute(sweep, tmp_path, monkeypatch):
    from study.records.preflight import PreflightError

    monkeypatch.setattr(toykind, "execute", _no_compute)
    monkeypatch.setattr(toykind, "memory_bytes", lambda c: {"state vectors": 2.0**43, "replay buffer": 2.0**20},
                        raising=False)
    with pytest.raises(PreflightError, match=r"needs about 8\.0 TiB \(state vectors 8\.0 TiB, replay buffer 1\.0 MiB\)"
                                             r" but .* of cpu memory is available"):
        run_sweep(sweep, Store(tmp_path), Execution(workers=0, progress=False))


_CONCURRENT = r"""
import sys, time
sys.path.insert(0, sys.argv[2])
import toykind
from study.pipeline.executors import Execution, run_sweep
from study.pipeline.sweep import load_sweep

real = toykind.execute

def logged(config, progress=None):
    with open(sys.argv[3], "a") as f:
        f.write(f"{config.env.id} {config.seed} {config.model.family} {config.model.lr}\n")
    return real(config, progress)

toykind.execute = logged
out = run_sweep(load_sweep(sys.argv[4], "paper"), sys.argv[1], Execution(workers=0, progress=False))
print(len(out))
"""


def test_two_sweeps_on_one_store_compute_each_run_once(sweep, local_results, tmp_path):
    import subprocess

    log = tmp_path / "computed.log"
    procs = [subprocess.Popen([sys.executable, "-c", _CONCURRENT, str(tmp_path / "results"), TESTS, str(log),
                               str(sweep.path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert [o.strip() for o, _ in outs] == ["6", "6"]
    lines = log.read_text().splitlines()
    assert len(lines) == 6 and len(set(lines)) == 6, lines  # every run computed once, by one of the two
    assert_same(run_sweep(sweep, tmp_path / "results", Execution(workers=0, progress=False)), local_results)


_PARENT = r"""
import os, sys
sys.path.insert(0, sys.argv[2])
import toykind
from study.pipeline.executors import Execution, run_sweep
from study.pipeline.sweep import load_sweep

print(os.getpid(), flush=True)
run_sweep(load_sweep(sys.argv[3], "paper"), sys.argv[1], Execution(workers=1, progress=True))
"""


def _children(pid):
    """Pids whose parent is pid (Linux /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = open(f"/proc/{d}/stat").read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d))
    return out


def _alive(pid):
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux /proc")
def test_pool_workers_exit_when_the_parent_is_killed(tmp_path):
    import signal
    import subprocess
    import time

    p = tmp_path / "slow.yaml"
    p.write_text(yaml.safe_dump({**SWEEP, "defaults": {"agents": 1, "sleep": 0.05, "env": {"steps": 400}}}))
    parent = subprocess.Popen([sys.executable, "-c", _PARENT, str(tmp_path / "results"), TESTS, str(p)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pid = int(parent.stdout.readline())
    deadline = time.time() + 60
    while "/400" not in parent.stderr.readline() and time.time() < deadline:
        pass  # wait for a worker's progress bar: the pool is up and computing
    kids = _children(pid)
    assert kids, "no worker processes found"
    os.kill(pid, signal.SIGKILL)
    parent.wait(timeout=10)
    deadline = time.time() + 5
    while any(_alive(k) for k in kids) and time.time() < deadline:
        time.sleep(0.1)
    assert not [k for k in kids if _alive(k)], "orphaned worker processes"


def test_dask_failing_run_is_one_line(sweep, cluster, tmp_path):
    import dataclasses

    bad = dataclasses.replace(sweep.runs[0], config=dataclasses.replace(sweep.runs[0].config, sleep=-1.0))
    with pytest.raises(SweepRunError) as e:
        run_sweep([bad, sweep.runs[1]], Store(tmp_path),
                  Execution(scheduler=cluster[0].scheduler_address, progress=False))
    lines = str(e.value).splitlines()
    assert lines[0].startswith("1 of 2 runs failed") and len(lines) == 2
    assert lines[1].startswith("  Line-v0 family=sgd seed=0: ValueError: sleep length must be non-negative")
    assert len(list(Store(tmp_path).results())) == 1


def test_dask_worker_checks_its_own_memory_before_computing(sweep, tmp_path, monkeypatch):
    from study.pipeline.tasks import Task, run_task
    from study.records.kinds import KINDS
    from study.records.preflight import PreflightError

    monkeypatch.setattr(toykind, "execute", _no_compute)
    monkeypatch.setattr(toykind, "memory_bytes", lambda c: {"state vectors": 2.0**60}, raising=False)
    spec = sweep.runs[0]
    task = Task(0, spec.kind, KINDS[spec.kind], spec.config, str(tmp_path), spec.label, 1, "dask")
    with pytest.raises(PreflightError, match=f"run {spec.label}: needs about 1.0 EiB"):
        run_task(task)


def test_memory_estimates_of_the_real_kinds():
    from study.base.config import from_dict
    from study.records.preflight import memory_estimate
    from study.trainers.barren_plateau import BarrenPlateauConfig
    from study.trainers.dqn import DQNRunConfig
    from study.trainers.packing import PackConfig

    one = memory_estimate("dqn", DQNRunConfig(agents=5))
    assert set(one) == {"state vectors", "batch", "replay buffer", "per-episode arrays", "per-step arrays"}
    pack = memory_estimate("dqn_pack", PackConfig(members=(DQNRunConfig(agents=2), DQNRunConfig(agents=3, seed=1))))
    assert pack == pytest.approx(one)
    big = memory_estimate("dqn", from_dict(DQNRunConfig, {"agents": 5, "dqn": {"buffer_size": 10**11}}))
    assert big["replay buffer"] > 1e13 and big["state vectors"] == one["state vectors"]
    # about 36 MB per agent at 16 qubits (measured, barren_plateau docstring)
    bp = memory_estimate("barren_plateau", BarrenPlateauConfig(qubits=(16,), agents=10, chunk=1))
    assert 30e6 < bp["state vectors"] < 45e6


def test_a_result_records_the_commit_of_the_code_that_ran(sweep, tmp_path, monkeypatch):
    """The commit is read when a task starts: a commit made while it trains is not what computed it."""
    calls = []
    monkeypatch.setattr(tasks, "environment_meta", lambda: calls.append("start"))
    real_put = store_mod.Store.put
    monkeypatch.setattr(store_mod.Store, "put", lambda self, *a, **k: (calls.append("put"), real_put(self, *a, **k))[1])
    run_sweep(sweep.runs[:1], Store(tmp_path), Execution(workers=0, progress=False))
    assert calls[:2] == ["start", "put"]
