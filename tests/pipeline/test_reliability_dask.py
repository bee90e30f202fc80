"""Dask endpoints that are not a working scheduler: an HTTP server or a silent listener, a scheduler without
workers, a scheduler killed mid-sweep, workers that cannot see the results folder. Each is one line within the
stated timeout (STUDY_DASK_TIMEOUT), and what was stored is kept. Everything binds 127.0.0.1 and stops itself."""
from __future__ import annotations

import http.server
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import toykind  # noqa: F401  (registers the toy kind in this process)
import yaml

from study.pipeline.sweep import load_sweep
from study.records.preflight import PreflightError
from study.records.store import Store

distributed = pytest.importorskip("distributed")

TESTS = Path(__file__).resolve().parents[1]
BOOT = "import sys, toykind; from study.cli import main; sys.exit(main(sys.argv[1:]))"
TIMEOUT_S = 3  # STUDY_DASK_TIMEOUT in these tests
SWEEP = {"kind": "toy", "description": "dask faults", "defaults": {"agents": 1, "env": {"steps": 10}},
         "groups": {"Line-v0": {"vary": {"seed": [0, 1, 2, 3, 4, 5]}}}, "profiles": {"paper": {}}}


@pytest.fixture
def sweep_file(tmp_path):
    p = tmp_path / "toy_dask.yaml"
    p.write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    return p


def _env(**extra) -> dict:
    path = os.pathsep.join(p for p in (str(TESTS), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, "STUDY_DASK_TIMEOUT": str(TIMEOUT_S), **extra}


def cli(args, cwd, timeout=60, **env):
    """``python -m study`` in a subprocess that is killed after ``timeout`` seconds (a hang fails the test)."""
    t0 = time.monotonic()
    try:
        p = subprocess.run([sys.executable, "-c", BOOT, *map(str, args)], cwd=cwd, env=_env(**env),
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"python -m study {' '.join(map(str, args))} still running after {timeout} s")
    return p, time.monotonic() - t0


@pytest.fixture
def silent_listener():
    """Accepts TCP connections on 127.0.0.1 and never says a word."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(8)
    try:
        yield f"tcp://127.0.0.1:{s.getsockname()[1]}"
    finally:
        s.close()


class _Quiet(http.server.BaseHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.fixture
def http_server():
    """An HTTP server on 127.0.0.1 (as a Dask dashboard on 8787 would be)."""
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Quiet)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        yield f"127.0.0.1:{srv.server_address[1]}"
    finally:
        srv.shutdown()
        srv.server_close()


@pytest.mark.parametrize("endpoint", ["silent_listener", "http_server"])
def test_an_endpoint_that_is_not_a_scheduler_is_one_line_within_the_timeout(tmp_path, sweep_file, endpoint,
                                                                             request):
    address = request.getfixturevalue(endpoint)
    p, seconds = cli(["run", sweep_file, "--scheduler", address, "--no-progress"], tmp_path)
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr[-2000:]
    assert address in p.stderr and "is not a Dask scheduler" in p.stderr, p.stderr
    assert seconds < TIMEOUT_S + 30  # interpreter start-up and imports included; the handshake itself is bounded
    assert not (tmp_path / "results" / "toy").exists()


def test_the_handshake_is_bounded_by_the_stated_timeout(silent_listener, tmp_path, sweep_file, monkeypatch):
    monkeypatch.setenv("STUDY_DASK_TIMEOUT", "1.5")
    from study.pipeline.executors import Execution, run_sweep

    outcome: list[BaseException | None] = []

    def sweep():  # in a thread, so that a hang fails the test instead of stopping it
        try:
            run_sweep(load_sweep(sweep_file, "paper"), Store(tmp_path / "results"),
                      Execution(scheduler=silent_listener, progress=False))
            outcome.append(None)
        except BaseException as e:
            outcome.append(e)

    thread = threading.Thread(target=sweep, daemon=True)
    thread.start()
    thread.join(1.5 + 3)
    assert outcome, "the sweep still waits on an endpoint that is not a scheduler"
    assert isinstance(outcome[0], PreflightError), outcome
    assert re.search(r"not a Dask scheduler .*within 1\.5 s", str(outcome[0])), outcome[0]


def test_bad_dask_timeout_is_one_line(tmp_path, sweep_file, silent_listener):
    p, _ = cli(["run", sweep_file, "--scheduler", silent_listener], tmp_path, STUDY_DASK_TIMEOUT="soon")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "STUDY_DASK_TIMEOUT='soon'" in p.stderr, p.stderr


def test_a_scheduler_without_workers_says_so_within_the_timeout(tmp_path, sweep_file):
    with distributed.LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        p, seconds = cli(["run", sweep_file, "--scheduler", address, "--no-progress"], tmp_path)
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr[-2000:]
    assert address in p.stderr and "no workers" in p.stderr, p.stderr
    assert seconds < TIMEOUT_S + 30


_SCHEDULER = r"""
import sys, time
import distributed
# scheduler and its one worker thread in this process: a SIGKILL takes both, and leaves no orphan
with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=1, protocol="tcp",
                              host="127.0.0.1", dashboard_address=None) as c:
    print(c.scheduler_address, flush=True)
    time.sleep(300)
"""


def test_a_scheduler_killed_mid_sweep_is_one_line_and_what_was_stored_is_kept(tmp_path, sweep_file):
    sched = subprocess.Popen([sys.executable, "-c", _SCHEDULER], env=_env(), stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True)
    run = None
    try:
        address = sched.stdout.readline().strip()
        assert address.startswith("tcp://127.0.0.1:"), address
        run = subprocess.Popen([sys.executable, "-c", BOOT, "run", str(sweep_file), "--scheduler", address,
                                "--no-progress", "--set", "sleep=0.05"], cwd=tmp_path, env=_env(),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        store, deadline = Store(tmp_path / "results"), time.monotonic() + 60
        while len(list(store.results())) < 2 and time.monotonic() < deadline and run.poll() is None:
            time.sleep(0.05)
        sched.send_signal(signal.SIGKILL)
        try:
            out, err = run.communicate(timeout=TIMEOUT_S + 40)
        except subprocess.TimeoutExpired:
            pytest.fail("the sweep did not end after its scheduler was killed")
    finally:
        for p in (run, sched):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert run.returncode == 1 and err.count("\n") == 1 and "Traceback" not in err, err[-3000:]
    stored = list(store.results())
    assert 2 <= len(stored) < 6
    assert f"lost the Dask scheduler {address}" in err and f"{len(stored)} of 6 runs are stored" in err, err
    again = subprocess.run([sys.executable, "-c", BOOT, "run", str(sweep_file), "--workers", "0", "--no-progress",
                            "--set", "sleep=0.05"],
                           cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=120)
    assert f"6 runs, {len(stored)} cached, {6 - len(stored)} computed" in again.stdout, again.stderr


def _private_mounts() -> bool:
    return shutil.which("unshare") is not None and subprocess.run(
        ["unshare", "-rm", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _private_mounts(), reason="needs unshare -rm (a worker with its own view of the disk)")
def test_workers_that_cannot_see_the_results_folder_are_named(tmp_path, sweep_file):
    from study.pipeline.executors import Execution, run_sweep

    shared = tmp_path / "shared"
    (shared / "results").mkdir(parents=True)
    with distributed.LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster.scheduler_address) as client:
        # a worker on "another machine": its own mount namespace with an empty folder over shared/
        worker = subprocess.Popen(
            ["unshare", "-rm", "sh", "-c", f"mount -t tmpfs none {shared} && exec {sys.executable} -m "
             f"distributed.cli.dask_worker {cluster.scheduler_address} --no-nanny --nthreads 1 --no-dashboard"],
            env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            client.wait_for_workers(1, timeout=60)
            (worker_address,) = client.nthreads()
            with pytest.raises(PreflightError) as e:
                run_sweep(load_sweep(sweep_file, "paper"), Store(shared / "results"),
                          Execution(scheduler=cluster.scheduler_address, progress=False))
        finally:
            os.killpg(worker.pid, signal.SIGKILL)
            worker.wait()
    text = str(e.value)
    assert str(shared / "results") in text and worker_address in text and "cannot see" in text, text
    assert "\n" not in text and list(Store(shared / "results").results()) == []


def test_a_worker_sees_its_memory_limit_and_a_killed_worker_is_said_as_memory():
    """The worker-side memory preflight reads the worker's --memory-limit, not only the machine's free memory; a
    KilledWorker is reported as a worker that died, most often past that limit."""
    from study.pipeline.backends import _killed_worker
    from study.records import preflight

    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, memory_limit="400MB") as cluster, \
            distributed.Client(cluster) as client:
        free = client.submit(preflight.available_memory, pure=False).result(timeout=60)
    assert free is not None and free <= 400e6
    assert preflight.available_memory() > 400e6  # here, outside any worker, the machine's own
    last = SimpleNamespace(address="tcp://127.0.0.1:1")  # the scheduler's WorkerState, as far as the text reads it
    killed = _killed_worker(distributed.KilledWorker("study-dqn-x", last, 3))
    assert "memory limit" in str(killed) and "\n" not in str(killed)
    other = ValueError("x")
    assert _killed_worker(other) is other


def test_workers_with_other_versions_are_refused_in_one_line(tmp_path, sweep_file, monkeypatch):
    """A worker whose torch (here: the client's, pretended otherwise) differs would store other bits under the
    same run hashes: the sweep stops before any compute, naming the worker and the versions."""
    from study.pipeline.executors import Execution, run_sweep
    from study.records import store as store_module

    real = store_module.environment_meta()
    fake = {**real, "versions": {**real["versions"], "torch": "0.0.1"}}
    monkeypatch.setattr(store_module, "environment_meta", lambda: fake)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        with pytest.raises(PreflightError) as e:
            run_sweep(load_sweep(sweep_file, "paper"), Store(tmp_path / "results"),
                      Execution(scheduler=cluster.scheduler_address, progress=False))
    text = str(e.value)
    assert "run other versions" in text and "torch" in text and "(here 0.0.1)" in text and "\n" not in text
    assert list(Store(tmp_path / "results").results()) == []
