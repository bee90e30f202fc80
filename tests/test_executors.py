"""Executors: cache hits, serial/pool/Dask equality, progress, and workers dying mid-run."""
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

TESTS = str(Path(__file__).resolve().parent)
sys.path.insert(0, TESTS)
import toykind  # noqa: E402

from study.executors import SweepRunError, run_sweep  # noqa: E402
from study.store import Store  # noqa: E402
from study.sweep import load_sweep  # noqa: E402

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
    return run_sweep(sweep, Store(tmp_path_factory.mktemp("local")), workers=2, progress=False)


def assert_same(a, b):
    assert [r.key for r in a] == [r.key for r in b]
    for x, y in zip(a, b):
        assert set(x.metrics) == set(y.metrics) == {"loss", "weights", "target"}
        for k in x.metrics:
            np.testing.assert_array_equal(x[k], y[k])


def test_local_pool_computes_every_run_in_spec_order(sweep, local_results):
    assert len(local_results) == 6 and (local_results.cached, local_results.computed) == (0, 6)
    assert [r.spec for r in local_results] == list(sweep.runs)
    assert all(not r.cached and r.meta["executor"] == "local" and r.meta["torch_threads"] == 1
               for r in local_results)
    assert len({r.key for r in local_results}) == 6
    # different configs give different metrics (the kind really uses its config)
    assert not np.array_equal(local_results[0]["loss"], local_results[1]["loss"])


def test_serial_equals_local_and_cache_hit_computes_nothing(sweep, local_results, tmp_path, monkeypatch):
    store = Store(tmp_path)
    serial = run_sweep(sweep, store, workers=0, progress=False)
    assert (serial.cached, serial.computed) == (0, 6)
    assert all(r.meta["executor"] == "serial" for r in serial)
    assert_same(serial, local_results)

    def no_compute(config, progress=None):
        raise AssertionError("a cached run was recomputed")

    monkeypatch.setattr(toykind, "execute", no_compute)
    again = run_sweep(sweep, store, workers=0, progress=False)
    assert (again.cached, again.computed) == (6, 0) and all(r.cached for r in again)
    assert_same(again, serial)
    again = run_sweep(sweep, store, workers=2, progress=False)  # no pool is started for cached runs
    assert (again.cached, again.computed) == (6, 0)


def test_partly_cached_sweep_computes_only_the_missing_runs(sweep, local_results, tmp_path):
    store = Store(tmp_path)
    run_sweep(sweep.runs[:2], store, workers=0, progress=False)
    out = run_sweep(sweep, store, workers=2, progress=False)
    assert (out.cached, out.computed) == (2, 4)
    assert [r.cached for r in out] == [True, True, False, False, False, False]
    assert_same(out, local_results)


def test_duplicate_runs_are_computed_once(sweep, tmp_path):
    specs = [sweep.runs[0], sweep.runs[0]]
    out = run_sweep(specs, Store(tmp_path), workers=0, progress=False)
    assert out.computed == 1 and out[0].key == out[1].key


def test_progress_bars_carry_the_kinds_postfix(sweep, tmp_path, capsys):
    out = run_sweep(sweep.runs[:2], Store(tmp_path), workers=2, progress=True)
    captured = capsys.readouterr()
    assert "Line-v0 family=sgd seed=0" in captured.err and "Line-v0 family=sgd seed=1" in captured.err
    assert "loss=" in captured.err and "agent_steps_per_s=" in captured.err and "40/40" in captured.err
    assert "2 runs, 0 cached, 2 computed" in captured.out
    assert out.summary() in captured.out


def test_pool_worker_killed_mid_run_then_rerun_completes(sweep, local_results, tmp_path, monkeypatch):
    crash = tmp_path / "crash-once"
    crash.touch()
    monkeypatch.setenv(toykind.CRASH_ENV, str(crash))
    store = Store(tmp_path / "results")
    with pytest.raises(SweepRunError, match="rerun to complete"):
        run_sweep(sweep, store, workers=2, progress=False)
    assert not crash.exists()  # a worker did die halfway
    partial = list(store.results())
    assert len(partial) < 6
    by_key = {r.key: r for r in local_results}
    for r in partial:  # whatever was completed is whole and correct
        np.testing.assert_array_equal(r["loss"], by_key[r.key]["loss"])
    out = run_sweep(sweep, store, workers=2, progress=False)
    assert (out.cached, out.computed) == (len(partial), 6 - len(partial))
    assert_same(out, local_results)
    store.clean_temp(min_age_s=0)
    assert store.temp_dirs() == []


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A real two-process Dask cluster whose workers can import the toy kind and see the crash switch."""
    distributed = pytest.importorskip("distributed")
    crash = tmp_path_factory.mktemp("crash") / "crash-once"
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", toykind.CRASH_ENV)}
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (TESTS, saved["PYTHONPATH"]) if p)
    os.environ[toykind.CRASH_ENV] = str(crash)  # inert until the file exists
    try:
        with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                                      dashboard_address=None) as c:
            yield c, crash
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def test_dask_equals_local(sweep, local_results, cluster, tmp_path):
    c, _ = cluster
    out = run_sweep(sweep, Store(tmp_path), scheduler=c.scheduler_address, progress=True)
    assert (out.cached, out.computed) == (0, 6)
    assert all(r.meta["executor"] == "dask" for r in out)
    assert len({r.meta["worker"] for r in out}) >= 1
    assert_same(out, local_results)


def test_dask_worker_killed_mid_run_leaves_nothing_corrupt(sweep, local_results, cluster, tmp_path):
    c, crash = cluster
    crash.touch()
    store = Store(tmp_path)
    out = run_sweep(sweep, store, scheduler=c.scheduler_address, progress=False)
    assert not crash.exists()  # one worker process died halfway through a run
    # Dask reran the lost run on a restarted worker; every result is whole and equals the local one
    assert (out.cached, out.computed) == (0, 6)
    assert_same(out, local_results)
    again = run_sweep(sweep, store, scheduler=c.scheduler_address, progress=False)
    assert (again.cached, again.computed) == (6, 0)


def test_serial_failure_raises_the_kinds_error_and_keeps_earlier_runs(sweep, tmp_path, monkeypatch):
    real = toykind.execute

    def fails_on_momentum(config, progress=None):
        if config.model.family == "momentum":
            raise ValueError("diverged")
        return real(config, progress)

    monkeypatch.setattr(toykind, "execute", fails_on_momentum)
    store = Store(tmp_path)
    with pytest.raises(ValueError, match="diverged"):
        run_sweep(sweep, store, workers=0, progress=False)
    assert [r.config.model.family for r in store.results()] == ["sgd", "sgd"]
    assert store.temp_dirs() == []
