"""Where a sweep's tasks run: in this process, on a local spawn pool (a worker that dies is named and its run
retried once), or on a Dask cluster (workers checked to see the store and to run the same versions).
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing as mp
import os
import queue as queue_mod
import signal
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

from ..base.errors import one_line
from ..records.preflight import PreflightError, dask_timeout
from .progress import Bars
from .tasks import Task, run_task


class SweepRunError(RuntimeError):
    """Some runs of a sweep failed; the others are in the store and a rerun skips them."""


PARENT_POLL_S = 0.2  # how often a pool worker checks that its parent is alive
_PROGRESS_QUEUE: Any = None  # set in each pool worker by its initializer
_RUNNING: Path = Path(".")  # the pool's folder of marks of the runs its workers are running (initializer)


def _watch_parent(parent_pid: int) -> None:
    """Exit this worker at once when the sweep process is gone (killed with SIGKILL, say)."""
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def _init_pool_worker(sys_path: list[str], q: Any, parent_pid: int, running: str) -> None:
    global _PROGRESS_QUEUE, _RUNNING
    _PROGRESS_QUEUE, _RUNNING = q, Path(running)
    for p in reversed(sys_path):
        if p not in sys.path:
            sys.path.insert(0, p)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True, name="parent-watchdog").start()


def _pool_task(task: Task) -> dict:
    mark = _RUNNING / f"{task.run_id}-{os.getpid()}"  # tells the sweep which run a worker that dies was running
    mark.touch()
    try:
        return run_task(task, _PROGRESS_QUEUE.put if _PROGRESS_QUEUE is not None else None)
    finally:
        mark.unlink(missing_ok=True)


def _dask_task(task: Task, queue_name: str | None) -> dict:
    # the queue travels by name: a pickled distributed.Queue argument deadlocks on unpickling
    sink = None
    if queue_name is not None:
        import distributed  # 0.9 s: loaded only on a Dask worker

        sink = distributed.Queue(queue_name).put
    return run_task(task, sink)


@contextlib.contextmanager
def _caller_threads():
    """Give this process's torch thread count (and OMP / MKL settings) back after a serial sweep set them."""
    saved = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else None
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if before is not None:
            torch.set_num_threads(before)


def run_serial(tasks: list[Task], bars: Bars, errors: dict) -> BaseException | None:
    """In this process, in order, at the tasks' torch thread count (the caller's is restored after); a failing
    run is recorded and the others still run. Returns the first run's exception (the cause of the
    SweepRunError, for --debug)."""
    first = None
    with _caller_threads():
        for t in tasks:
            try:
                run_task(t, bars.handle if bars.enabled else None)
            except Exception as e:
                errors[t.run_id] = e
                first = first or e
            bars.finished(t.run_id, t.run_id not in errors)
    return first


def _drain(q: Any, bars: Bars) -> None:
    if q is None:
        return
    while True:
        try:
            bars.handle(q.get_nowait())
        except (queue_mod.Empty, EOFError, OSError):
            return


def run_pool(tasks: list[Task], workers: int, bars: Bars, errors: dict) -> None:
    """On a spawn pool; a worker that dies (killed, out of memory) is named, the run it was running is
    retried once in a fresh pool, and the runs it took down with the pool go on there."""
    retried: set[int] = set()
    with tempfile.TemporaryDirectory(prefix="study-pool-") as running:
        while tasks:
            crashed = _pool_round(tasks, workers, bars, errors, Path(running))
            again = []
            for t in tasks:
                if t.run_id not in crashed:
                    continue
                why = crashed[t.run_id]
                if why is None and any(crashed.values()):  # not the one that crashed: the broken pool took it down
                    again.append(t)
                    continue
                why = why or "died"  # no worker named: each run the pool left undone counts it
                if t.run_id in retried:
                    errors[t.run_id] = f"its pool worker {why}, also when retried"
                    bars.finished(t.run_id, False)
                else:
                    print(f"warning: {t.label}: its pool worker {why}; retrying it once (the other runs go on)",
                          file=sys.stderr, flush=True)
                    retried.add(t.run_id)
                    again.append(t)
            tasks = again


def _pool_round(tasks: list[Task], workers: int, bars: Bars, errors: dict, running: Path) -> dict[int, str | None]:
    """Run ``tasks`` on one pool; returns the tasks a broken pool left undone, with how its worker died for the
    ones that were running in a worker that died (None for the others)."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue() if bars.enabled else None  # handed over at worker start: no manager process
    ex = cf.ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx,
                                initializer=_init_pool_worker, initargs=(list(sys.path), q, os.getpid(), str(running)))
    broken: dict[int, str | None] = {}
    procs: dict[int, Any] = {}
    try:
        futures = {ex.submit(_pool_task, t): t for t in tasks}
        pending = set(futures)
        while pending:
            procs.update(getattr(ex, "_processes", None) or {})
            done, pending = cf.wait(pending, timeout=0.1, return_when=cf.FIRST_COMPLETED)
            _drain(q, bars)
            for f in done:
                t = futures[f]
                exc = f.exception()
                if isinstance(exc, cf.process.BrokenProcessPool):
                    broken[t.run_id] = None
                    continue
                if exc is not None:
                    errors[t.run_id] = exc
                bars.finished(t.run_id, exc is None)
        _drain(q, bars)
    except BaseException:
        for p in list(getattr(ex, "_processes", {}).values()):  # our own workers
            p.terminate()
        raise
    finally:
        ex.shutdown(wait=True, cancel_futures=True)
        if q is not None:
            q.close()
            q.cancel_join_thread()
    for mark in running.iterdir():  # <run id>-<pid>: what each worker was running when the pool broke
        rid, pid = (int(x) for x in mark.name.split("-"))
        code = procs[pid].exitcode if pid in procs else None
        if rid in broken and code not in (None, 0, -signal.SIGTERM):
            how = f"was killed by signal {-code}" if code < 0 else f"exited with code {code}"
            broken[rid] = f"(pid {pid}) {how}"
        mark.unlink()
    return broken


class SchedulerLost(SweepRunError):
    """The Dask scheduler went away mid-sweep (run_sweep adds what is stored)."""


def _client(scheduler: Any):
    """(client, whether this call opened it) for a scheduler address or an existing distributed.Client."""
    import distributed  # 0.9 s: loaded only when a sweep runs on a Dask cluster

    if isinstance(scheduler, distributed.Client):
        return scheduler, False
    try:
        return distributed.Client(scheduler, timeout=f"{dask_timeout()}s"), True
    except (OSError, TimeoutError, ValueError) as e:
        raise SweepRunError(f"cannot reach the Dask scheduler {scheduler!r}: {one_line(e)}") from None


def _address(client: Any) -> str:
    return str(getattr(client.scheduler, "address", None) or client.scheduler_info().get("address", "?"))


@contextlib.contextmanager
def quiet_distributed(on: bool = True):
    """No log records from distributed's client while a sweep runs on it, until its client is closed: a lost
    scheduler or worker is reported in one line by the sweep, not by reconnection tracebacks."""
    if on:
        import distributed  # noqa: F401  (0.9 s: a Dask sweep only; its import sets up the handlers below)
    handlers = logging.getLogger("distributed").handlers if on else []
    drop = logging.Filter("study-nothing")  # passes records of that logger only: none
    for h in handlers:
        h.addFilter(drop)
    try:
        yield
    finally:
        for h in handlers:
            h.removeFilter(drop)


def check_workers_see(client: Any, root: str | os.PathLike) -> None:
    """Every Dask worker sees the results folder: a probe file written here must exist there."""
    probe = Path(root) / f".probe-{uuid.uuid4().hex}"
    probe.write_text("")
    try:
        seen = client.run(os.path.isfile, str(probe), on_error="return")
    finally:
        with contextlib.suppress(OSError):
            probe.unlink()
    blind = sorted(w for w, ok in seen.items() if ok is not True)
    if blind:
        raise PreflightError(f"{len(blind)} of {len(seen)} Dask workers ({', '.join(blind)}) cannot see the results "
                             f"folder {Path(root)}: a file written there is missing on their side; --results must "
                             f"name a folder the workers share, at the same path")


SAME_VERSIONS = ("torch", "numpy", "gymnasium", "study")  # what decides a run's bits on a worker (docs/cluster.md)


def _versions_here() -> dict:
    from ..records.store import environment_meta  # the versions every stored result records

    versions = environment_meta()["versions"]
    return {k: versions.get(k) for k in SAME_VERSIONS}


def check_workers_versions(client: Any) -> None:
    """Every Dask worker runs the client's torch, numpy, gymnasium and qrl-study: a worker with other versions
    would store results of other bits beside these, under the same run hashes. Refused in one line."""
    here = _versions_here()
    seen = client.run(_versions_here, on_error="return")
    other = {w: v for w, v in sorted(seen.items()) if v != here}
    if other:
        w, v = next(iter(other.items()))
        diff = ", ".join(f"{k} {v.get(k) if isinstance(v, dict) else '?'} (here {here[k]})" for k in SAME_VERSIONS
                         if not isinstance(v, dict) or v.get(k) != here[k])
        raise PreflightError(f"{len(other)} of {len(seen)} Dask workers run other versions than this client (first "
                             f"{w}: {diff}): their results would not be this one's bits; install the same "
                             f"environment.lock on the workers")


@contextlib.contextmanager
def connected(scheduler: Any):
    """One Dask client for a whole sweep (None stays None): sizing and running share it."""
    if scheduler is None:
        yield None
        return
    client, own = _client(scheduler)
    try:
        yield client
    finally:
        if own:
            with contextlib.suppress(Exception):  # a lost scheduler: nothing left to close cleanly
                client.close(timeout=dask_timeout() if client.status == "running" else 1)


def cluster_threads(scheduler: Any) -> int:
    """Worker threads of a Dask cluster: what packs and shards are sized for (not this machine's cores).
    A cluster without workers fails once :func:`study.records.preflight.dask_timeout` has passed without one."""
    client, own = _client(scheduler)
    try:
        timeout = dask_timeout()
        try:
            client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            address = _address(client)
            raise PreflightError(f"scheduler {address!r} has no workers (none joined within {timeout:g} s); "
                                 f"start some with: dask worker {address}") from None
        return max(1, sum(client.nthreads().values()))
    finally:
        if own:
            client.close()


def run_dask(tasks: list[Task], scheduler: Any, bars: Bars, errors: dict) -> None:
    import distributed  # 0.9 s: loaded only when a sweep runs on a Dask cluster

    client, own = _client(scheduler)
    q, address, lost_since = None, _address(client), None
    try:
        qname = f"study-progress-{uuid.uuid4().hex}" if bars.enabled else None
        if qname is not None:
            q = distributed.Queue(qname, client=client)
        futures = {client.submit(_dask_task, t, qname, key=f"study-{t.kind}-{t.run_id}-{uuid.uuid4().hex[:8]}",
                                 pure=False): t for t in tasks}
        pending = set(futures)
        while pending:
            if client.status != "running":  # reconnecting, or given up: the scheduler is gone
                lost_since = lost_since or time.monotonic()
                if client.status in ("closing", "closed") or time.monotonic() - lost_since > dask_timeout():
                    raise SchedulerLost(f"lost the Dask scheduler {address} mid-sweep")
                time.sleep(0.1)
                continue
            lost_since = None
            done = {f for f in pending if f.done()}
            pending -= done
            if q is not None:
                try:
                    for msg in q.get(batch=True):
                        bars.handle(msg)
                except Exception:
                    pass
            for f in done:
                t = futures[f]
                try:
                    f.result()
                    ok = True
                except Exception as e:
                    if client.status != "running" or type(e).__name__ == "FutureCancelledError":
                        raise SchedulerLost(f"lost the Dask scheduler {address} mid-sweep") from None
                    errors[t.run_id] = _killed_worker(e)
                    ok = False
                bars.finished(t.run_id, ok)
            if pending:
                time.sleep(0.1)
    finally:
        if q is not None and lost_since is None:
            try:
                q.close()
            except Exception:
                pass
        if own:
            with contextlib.suppress(Exception):
                client.close(timeout=dask_timeout() if lost_since is None else 1)


def _killed_worker(e: Exception) -> Exception:
    """Dask's KilledWorker, said as what it most often is: the worker process died while running the task, as a
    worker's nanny kills one that passes its --memory-limit; other errors as they are."""
    if type(e).__name__ != "KilledWorker":
        return e
    return SweepRunError(f"a Dask worker died while running it ({one_line(e)}); most often it passed its memory "
                         "limit (dask worker --memory-limit: the nanny kills a worker at 95% of it): give the workers "
                         "more memory, or lower the run's agents, buffer or qubits")
