"""Run the missing runs of a sweep: in-process, on a local process pool, or on a Dask cluster.

Every backend runs the same task function: it executes one run and writes its
result into the store atomically (see :mod:`study.records.store`), so a worker that
dies mid-run leaves at most a temp dir and rerunning the sweep completes it.
Runs already in the store are loaded, never recomputed, and a lock per run key
makes concurrent sweeps on one store compute each run once. Before anything is
computed the folder, devices, scheduler and memory are checked
(:mod:`study.records.preflight`); a failing run is reported in one line. A local worker that dies is named
and its run retried once; the runs it took down with the pool go on.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing as mp
import os
import queue as queue_mod
import signal
import socket
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from tqdm import tqdm  # the terminal's bars: tqdm.auto in a notebook kernel warns on stderr (no ipywidgets)

from ..base.calibrate import fmt_seconds
from ..base.errors import DivergedError, RunsFailed, one_line
from ..base.fileio import remove
from ..records import checkpoint
from ..records import kinds as runs_mod
from ..records.digest import store_run
from ..records.preflight import PreflightError, check_runs, check_worker, dask_timeout
from ..records.results import Result
from ..records.store import Store, environment_meta
from . import scheduling
from .specs import RunSpec, Sweep

PROGRESS_INTERVAL_S = 0.25  # workers send at most this often per run (plus the final update)


class SweepRunError(RuntimeError):
    """Some runs of a sweep failed; the others are in the store and a rerun skips them."""


@dataclass(frozen=True)
class Task:
    """What a worker needs for one run; carries the kind's registry entry for kinds added at runtime."""

    run_id: int
    kind: str
    entry: str  # the kind's runs.KINDS entry, "module:object"
    config: Any
    root: str
    label: str
    torch_threads: int | None
    backend: str
    members: tuple[str, ...] = ()  # a pack's member labels: a failing member is reported by its own
    member_kind: str = ""  # a pack's members' kind
    sweep: str = ""  # the sweep that computes it, recorded in meta.json: what it computed, not waited for


class SweepResults(list):
    """``list[Result]`` in spec order, plus how many were cached/computed and the wall time."""

    name: str = ""
    cached: int = 0
    computed: int = 0
    waited: int = 0  # missing when the sweep began, computed meanwhile by another process and loaded
    wall_seconds: float = 0.0

    def summary(self) -> str:
        waited = f", {self.waited} computed by another process meanwhile" if self.waited else ""
        return (f"{self.name + ': ' if self.name else ''}{len(self)} runs, {self.cached} cached, "
                f"{self.computed} computed{waited}, wall {fmt_seconds(self.wall_seconds)}")


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def set_torch_threads(n: int | None) -> None:
    """Torch's thread count here, and OMP / MKL's for the processes this one starts (None: leave as is)."""
    if n is None:
        return
    os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = str(n)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)


def run_task(task: Task, sink: Callable[[tuple], None] | None = None) -> dict:
    """Execute one run and write it to the store; ``sink`` receives progress messages."""
    runs_mod.register(task.kind, task.entry)  # a fresh worker process learns the kinds its tasks carry
    set_torch_threads(task.torch_threads)
    execute = runs_mod.kind(task.kind).execute  # imports the kind (and torch, if it uses it)
    environment_meta()  # pinned now (cached per process): the commit of the code that runs, not HEAD at its end
    set_torch_threads(task.torch_threads)
    if task.backend == "dask":  # a cluster worker checks its own device and memory before computing
        check_worker(task.kind, task.config, task.label)
    last = [0.0]

    def progress(done: int, total: int, **postfix: Any) -> None:
        now = time.monotonic()
        if sink is not None and (now - last[0] >= PROGRESS_INTERVAL_S or done >= total):
            last[0] = now
            try:
                sink(("progress", task.run_id, done, total, postfix))
            except Exception:  # progress is best effort; never fail a run over it
                pass

    if sink is not None:
        sink(("start", task.run_id, 0, 0, {}))
    store = Store(task.root)
    key = store.key(task.kind, task.config)
    if task.members:  # a pack: each member is its own run
        computed = _run_pack(task, store, execute, progress)
    else:
        with store.lock(task.kind, key):  # another sweep on this store may be computing it
            computed = store.get(task.kind, task.config) is None
            if computed:
                store_run(store, task.kind, task.config, *_execute(task, task.config, execute, progress))
    if sink is not None:
        sink(("end", task.run_id, 0, 0, {}))
    return {"run_id": task.run_id, "key": key, "computed_here": computed}


def _execute(task: Task, config: Any, execute: Callable, progress: Callable) -> tuple[dict, dict]:
    """(metrics, meta) of one run of ``task``'s kind, resumed from its checkpoint if it has one."""
    started, t0 = _now(), time.perf_counter()
    metrics, resumed = checkpoint.run(task.root, task.kind, config, execute, progress)  # resumes a killed run
    meta = {"started": started, "ended": _now(), "wall_seconds": time.perf_counter() - t0,
            "executor": task.backend, "worker": f"{socket.gethostname()}:{os.getpid()}",
            "torch_threads": task.torch_threads, "sweep": task.sweep}
    if resumed:  # started and wall_seconds are this process's part; the trainer's clock is in the metrics
        meta["resumed"] = True
    return metrics, meta


def _run_pack(task: Task, store: Store, execute: Callable, progress: Callable) -> bool:
    """Train a pack's missing members as one stack and store each under its own hash, as if it ran alone.

    Each member run is locked, as it would be alone, so that overlapping sweeps compute it once; a member
    that diverges fails by its own label and the others are trained again without it and stored. A pack
    that fails is not planned again as recorded (scheduling._pack_record)."""

    packs, member_kind = runs_mod.kind(task.kind), task.member_kind
    pack, labels = task.config, list(task.members) or [f"{task.label} member {i}" for i in range(len(
        task.config.members))]
    keys = [store.key(member_kind, m) for m in pack.members]
    failures: list[tuple[str, str]] = []
    with contextlib.ExitStack() as locks:
        for key in sorted(set(keys)):  # one order for every process: no deadlock between overlapping packs
            locks.enter_context(store.lock(member_kind, key))
        todo = [i for i, m in enumerate(pack.members) if store.get(member_kind, m) is None]
        computed = bool(todo)
        try:
            while todo:
                sub = packs.pack([pack.members[i] for i in todo])
                try:
                    metrics, meta = _execute(task, sub, execute, progress)
                except DivergedError as e:
                    if e.agent is None:
                        raise
                    j, first = _member_of(sub, e.agent)
                    member = sub.members[j]
                    local = member.first_agent + e.agent - first
                    failures.append((labels[todo[j]], str(DivergedError(e.step, f"agent {local}:"
                                                                        f" {e.what.split(': ', 1)[-1]}"))))
                    remove(checkpoint.path_for(task.root, task.kind, sub).parent)  # it would diverge again
                    todo.pop(j)
                    continue
                meta = {**meta, "packed_in": store.key(task.kind, sub), "packed_members": len(todo)}
                for i, part in zip(todo, packs.unpack(sub, metrics), strict=True):
                    store_run(store, member_kind, pack.members[i], part, meta)
                break
        except Exception as e:  # every member still to train fails with the pack, each by its own label
            scheduling.forget_pack(store, task.kind, pack)
            raise RunsFailed(failures + [(labels[i], one_line(e)) for i in todo]) from e
    if failures:
        scheduling.forget_pack(store, task.kind, pack)
        raise RunsFailed(failures)
    return computed


def _member_of(pack: Any, agent: int) -> tuple[int, int]:
    """(member index, its first row) of stack row ``agent`` of a pack."""
    first = 0
    for j, m in enumerate(pack.members):
        if agent < first + m.agents:
            return j, first
        first += m.agents
    raise ValueError(f"agent {agent} is not in the pack")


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


class _Bars:
    """tqdm bars: one over tasks (a task is a run, or several runs packed together, or a shard of one),
    one per task while it runs (postfix from the kind). A finished task's bar gives way to one line above the
    bars, so that nothing printed after the sweep lands on a bar left behind."""

    def __init__(self, enabled: bool, labels: dict[int, str], total: int, name: str):
        self.enabled, self.labels, self.bars, self.done = enabled, labels, {}, set()
        self.overall = None
        if enabled:
            self.overall = tqdm(total=total, desc=f"{name or 'sweep'}: tasks", unit="task", position=0)

    def handle(self, msg: tuple) -> None:
        if not self.enabled:
            return
        event, rid, done, total, postfix = msg
        if rid in self.done:
            return
        bar = self.bars.get(rid)
        if bar is None and event != "end":
            bar = self.bars[rid] = tqdm(desc=self.labels[rid], total=total or None, leave=False)
        if event == "progress" and bar is not None:
            if total and bar.total != total:
                bar.total = total
            bar.set_postfix(postfix, refresh=False)
            bar.update(done - bar.n)  # update() refreshes at most every mininterval

    def finished(self, rid: int, ok: bool) -> None:
        if not self.enabled:
            return
        self.done.add(rid)
        bar = self.bars.pop(rid, None)
        if bar is not None:
            elapsed = fmt_seconds(bar.format_dict.get("elapsed", 0.0))
            bar.close()
            tqdm.write(f"{self.labels[rid]}: {'done' if ok else 'FAILED'} in {elapsed}"
                            + (f" ({bar.postfix})" if bar.postfix else ""))
        self.overall.update(1)

    def close(self) -> None:
        if self.enabled:
            for bar in self.bars.values():
                bar.close()
            self.overall.close()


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


def _run_serial(tasks: list[Task], bars: _Bars, errors: dict) -> BaseException | None:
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


def _drain(q: Any, bars: _Bars) -> None:
    if q is None:
        return
    while True:
        try:
            bars.handle(q.get_nowait())
        except (queue_mod.Empty, EOFError, OSError):
            return


def _run_pool(tasks: list[Task], workers: int, bars: _Bars, errors: dict) -> None:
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


def _pool_round(tasks: list[Task], workers: int, bars: _Bars, errors: dict, running: Path) -> dict[int, str | None]:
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
def _quiet_distributed(on: bool = True):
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
def _connected(scheduler: Any):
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


def _run_dask(tasks: list[Task], scheduler: Any, bars: _Bars, errors: dict) -> None:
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


def _lookup(specs: Sequence[RunSpec], store: Store) -> tuple[list[Result | None], list[int]]:
    """The stored result of every spec (None if missing) and the first index of each missing run."""
    results: list[Result | None] = []
    first: dict[tuple[str, str], int] = {}  # (kind, hash) -> first index; duplicates run once
    for i, spec in enumerate(specs):
        r = store.get(spec.kind, spec.config)
        results.append(r)
        if r is None:
            first.setdefault((spec.kind, store.key(spec.kind, spec.config)), i)
    return results, sorted(first.values())


def _compute(specs: Sequence[RunSpec], missing: list[int], store: Store, scheduler: Any, workers: int | None,
             progress: bool, torch_threads: int | None, name: str, sweep: str = "") -> None:
    """Check, then compute the missing runs; raise SweepRunError listing every failed run."""
    backend = "dask" if scheduler is not None else "serial" if workers == 0 else "local"
    check_runs([specs[i] for i in missing], store.root, scheduler)
    with contextlib.suppress(OSError):
        store.clean_temp()
    root = str(store.root.resolve())
    tasks = [Task(i, specs[i].kind, runs_mod.KINDS[specs[i].kind], specs[i].config, root,
                  specs[i].label, torch_threads, backend,
                  getattr(specs[i], "members", ()), getattr(specs[i], "member_kind", ""), sweep)
             for i in missing]
    bars = _Bars(progress, {t.run_id: t.label for t in tasks}, len(tasks), name)
    errors: dict[int, BaseException | str] = {}
    cause = None
    try:
        if backend == "dask":
            _run_dask(tasks, scheduler, bars, errors)
        elif backend == "serial":
            cause = _run_serial(tasks, bars, errors)
        else:
            _run_pool(tasks, min(workers or os.cpu_count() or 1, len(tasks)), bars, errors)
    finally:
        bars.close()
    if errors:
        errs = [pair for i, e in sorted(errors.items()) for pair in _failures(specs[i].label, e)]
        stored = _stored_runs(tasks, store)
        failed = [label for label, _ in errs if not stored.get(label, False)]
        runs, kept = len(stored), sum(stored.values())
        others = ("" if kept == 0 else " (the others are stored)") if kept == runs - len(failed) else \
            f" ({kept} of {runs} are stored)"
        lines = [f"  {label}: {msg}" + (" (stored nonetheless)" if stored.get(label) else "") for label, msg in errs]
        raise SweepRunError(f"{len(failed)} of {runs} runs failed{others}; rerun to complete the sweep "
                            f"once the cause below is fixed:\n" + "\n".join(lines)) from cause


def _stored_runs(tasks: list[Task], store: Store) -> dict[str, bool]:
    """Whether each run of ``tasks`` (a pack's members by their own labels) is stored now: what the closing line
    counts, whatever the errors said (docs/store.md#what-the-store-guarantees)."""
    out = {}
    for t in tasks:
        pairs = zip(t.members, [(t.member_kind, m) for m in t.config.members], strict=True) if t.members else [
            (t.label, (t.kind, t.config))]
        out.update({label: _is_stored(store, *run) for label, run in pairs})
    return out


def _is_stored(store: Store, kind: str, config: Any) -> bool:
    try:
        return store.get(kind, config) is not None
    except Exception:  # an unreadable store: not stored
        return False


def _failures(label: str, error: BaseException | str) -> list[tuple[str, str]]:
    """(label, one line) of each run a failed task leaves undone: a pack names its failed members."""
    if isinstance(error, RunsFailed):
        return error.failures
    return [(label, error if isinstance(error, str) else one_line(error))]


def interrupted_note(specs: Sequence[RunSpec], store: Store, now: float | None = None) -> str:
    """What an interrupted sweep keeps: ``3 of 12 runs stored; a rerun resumes CartPole-v0 C=500 and
    CartPole-v0 C=1000 from their checkpoint of 40 s ago; the other 7 start from the beginning``."""
    now = time.time() if now is None else now
    kept = [s for s in specs if store.contains(s.kind, s.config)]
    label = {store.key(s.kind, s.config): s.label for s in specs}
    partial = store.root / checkpoint.PARTIAL_DIR
    resumes, covered = [], set()
    for ck in sorted(partial.glob(f"*/{checkpoint.CHECKPOINT_FILE}"), key=lambda p: p.stat().st_mtime):
        key = ck.parent.name.rsplit("-", 1)[-1]
        members = [key]
        record = partial / scheduling.PACKS_DIR / f"{key}.json"
        with contextlib.suppress(OSError, ValueError):  # a pack: its members' keys
            members = scheduling.read_pack_record(record) if record.is_file() else members
        mine = [k for k in members if k in label and label[k] not in covered]
        if mine:
            covered.update(label[k] for k in mine)
            resumes.append(f"{', '.join(label[k] for k in mine)} from their checkpoint of "
                           f"{fmt_seconds(max(0.0, now - ck.stat().st_mtime))} ago")
    rest = len(specs) - len(kept) - len(covered)
    words = [f"{len(kept)} of {len(specs)} runs stored"]
    words += [f"a rerun resumes {'; '.join(resumes)}"] if resumes else []
    words += [f"{'the other' if resumes else 'a rerun starts the other'} {rest} from the beginning"] if rest else []
    return "; ".join(words)


def run_sweep(sweep_or_specs: Sweep | Iterable[RunSpec], store: Store | str | os.PathLike = "results",
              scheduler: Any = None, workers: int | None = None, progress: bool = True,
              torch_threads: int | None = 1) -> SweepResults:
    """Results of every run in spec order; missing runs are computed, cached ones loaded.

    ``scheduler="tcp://host:port"`` (or a distributed.Client) runs on Dask, and
    the store root must then be a filesystem the workers share; ``workers=0``
    runs in this process; otherwise a spawn process pool of ``workers`` (default
    min(cpu count, missing runs)). ``torch_threads`` is set in pool and Dask
    workers and, for the sweep's duration, in this process on the serial path
    (small circuits run many times slower on all cores); None leaves it alone. Failed
    runs raise one SweepRunError (one line per run) after the others finished.
    """
    t0 = time.perf_counter()
    store = store if isinstance(store, Store) else Store(store)
    name = sweep_or_specs.name if isinstance(sweep_or_specs, Sweep) else ""
    specs: Sequence[RunSpec] = list(sweep_or_specs.runs if isinstance(sweep_or_specs, Sweep) else sweep_or_specs)
    results, missing = _lookup(specs, store)
    sweep = uuid.uuid4().hex[:16]
    if missing:
        checkpoint.interval_seconds()  # STUDY_CHECKPOINT_SECONDS, read by every run that checkpoints
        scheduling.scheduling_on()  # STUDY_SCHEDULE: a misspelt value is one line, before any compute
        check_runs([specs[i] for i in missing], store.root, scheduler)  # before any calibration or compute
        with _quiet_distributed(scheduler is not None), _connected(scheduler) as client:
            slots = workers if client is None else cluster_threads(client)  # what packs and shards divide
            if client is not None:
                check_workers_see(client, store.root.resolve())
                check_workers_versions(client)
            try:
                scheduling.schedule([specs[i] for i in missing], store, slots, lambda todo: _compute(  # packs, shards
                    todo, list(range(len(todo))), store, client, workers, progress, torch_threads, name, sweep))
            except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM: say what is kept and where each run goes on
                try:
                    note = interrupted_note(specs, store)
                except Exception:  # the store is not readable now: the plain interruption
                    raise e from None
                raise type(e)(note) from None
            except SchedulerLost as e:
                kept = sum(store.contains(s.kind, s.config) for s in specs)
                raise SweepRunError(f"{e}; {kept} of {len(specs)} runs are stored and kept, rerun once it is back "
                                    f"to compute the other {len(specs) - kept}") from None
    out = SweepResults()
    for i, spec in enumerate(specs):
        r = results[i]
        if r is None:
            r = store.get(spec.kind, spec.config)
            if r is None:
                where = " (were the Dask workers writing to a folder of their own?)" if scheduler is not None else ""
                raise SweepRunError(f"{spec.label}: computed but not found in {store.root}{where}")
            r.cached = False
        out.append(r)
    out.name = name
    out.cached = sum(r is not None for r in results)
    out.computed = sum(out[i].meta.get("sweep") == sweep or "shards" in out[i].meta for i in missing)
    out.waited = len(missing) - out.computed
    out.wall_seconds = time.perf_counter() - t0
    if progress:
        print(out.summary(), flush=True)
    return out
