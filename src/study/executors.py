"""Run the missing runs of a sweep: in-process, on a local process pool, or on a Dask cluster.

Every backend runs the same task function: it executes one run and writes its
result into the store atomically (see :mod:`study.store`), so a worker that
dies mid-run leaves at most a temp dir and rerunning the sweep completes it.
Runs already in the store are loaded, never recomputed.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import queue as queue_mod
import socket
import sys
import time
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any, Callable, Iterable, Sequence

from . import runs as runs_mod
from .store import Result, Store
from .sweep import RunSpec, Sweep

PROGRESS_INTERVAL_S = 0.25  # workers send at most this often per run (plus the final update)


class SweepRunError(RuntimeError):
    """Some runs of a sweep failed; the others are in the store and a rerun skips them."""


@dataclass(frozen=True)
class Task:
    """What a worker needs for one run; carries the kind's registry entry for kinds added at runtime."""

    run_id: int
    kind: str
    entry: runs_mod.RunKind
    config: Any
    root: str
    label: str
    torch_threads: int | None
    backend: str


class SweepResults(list):
    """``list[Result]`` in spec order, plus how many were cached/computed and the wall time."""

    name: str = ""
    cached: int = 0
    computed: int = 0
    wall_seconds: float = 0.0

    def summary(self) -> str:
        return (f"{self.name + ': ' if self.name else ''}{len(self)} runs, {self.cached} cached, "
                f"{self.computed} computed, wall {_fmt_seconds(self.wall_seconds)}")


def _fmt_seconds(s: float) -> str:
    if s < 60:
        return f"{s:.1f} s"
    if s < 3600:
        return f"{s / 60:.1f} min"
    return f"{int(s // 3600)} h {int(s % 3600 // 60)} min"


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _set_torch_threads(n: int | None) -> None:
    if n is None:
        return
    os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = str(n)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)


def run_task(task: Task, sink: Callable[[tuple], None] | None = None) -> dict:
    """Execute one run and write it to the store; ``sink`` receives progress messages."""
    if task.kind not in runs_mod.KINDS:
        runs_mod.KINDS[task.kind] = task.entry
    _set_torch_threads(task.torch_threads)
    execute = runs_mod.kind(task.kind).load("execute")  # imports the kind (and torch, if it uses it)
    _set_torch_threads(task.torch_threads)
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
    started, t0 = _now(), time.perf_counter()
    metrics = execute(task.config, progress)
    wall = time.perf_counter() - t0
    meta = {"started": started, "ended": _now(), "wall_seconds": wall, "executor": task.backend,
            "worker": f"{socket.gethostname()}:{os.getpid()}", "torch_threads": task.torch_threads}
    result = Store(task.root).put(task.kind, task.config, metrics, meta)
    if sink is not None:
        sink(("end", task.run_id, 0, 0, {}))
    return {"run_id": task.run_id, "key": result.key, "wall_seconds": wall}


def _init_pool_worker(sys_path: list[str]) -> None:
    for p in reversed(sys_path):
        if p not in sys.path:
            sys.path.insert(0, p)


def _pool_task(task: Task, q: Any) -> dict:
    return run_task(task, q.put if q is not None else None)


def _dask_task(task: Task, queue_name: str | None) -> dict:
    # the queue travels by name: a pickled distributed.Queue argument deadlocks on unpickling
    sink = None
    if queue_name is not None:
        import distributed

        sink = distributed.Queue(queue_name).put
    return run_task(task, sink)


class _Bars:
    """tqdm bars: one over runs, one per configuration while it runs (postfix from the kind)."""

    def __init__(self, enabled: bool, labels: dict[int, str], total: int, name: str):
        self.enabled, self.labels, self.bars, self.done = enabled, labels, {}, set()
        self.overall = None
        if enabled:
            from tqdm.auto import tqdm

            self.tqdm = tqdm
            self.overall = tqdm(total=total, desc=f"{name or 'sweep'}: runs", unit="run", position=0)

    def handle(self, msg: tuple) -> None:
        if not self.enabled:
            return
        event, rid, done, total, postfix = msg
        if rid in self.done:
            return
        bar = self.bars.get(rid)
        if bar is None and event != "end":
            bar = self.bars[rid] = self.tqdm(desc=self.labels[rid], total=total or None, leave=True)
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
            if not ok:
                bar.set_description(self.labels[rid] + " FAILED")
            bar.close()
        self.overall.update(1)

    def close(self) -> None:
        if self.enabled:
            for bar in self.bars.values():
                bar.close()
            self.overall.close()


def _run_serial(tasks: list[Task], bars: _Bars) -> None:
    """In this process, in order; a failing run raises at once with its own traceback."""
    for t in tasks:
        run_task(t, bars.handle if bars.enabled else None)
        bars.finished(t.run_id, True)


def _drain(q: Any, bars: _Bars) -> None:
    if q is None:
        return
    while True:
        try:
            bars.handle(q.get_nowait())
        except (queue_mod.Empty, EOFError, OSError):
            return


def _run_pool(tasks: list[Task], workers: int, bars: _Bars, errors: dict) -> None:
    ctx = mp.get_context("spawn")
    manager = ctx.Manager() if bars.enabled else None
    q = manager.Queue() if manager is not None else None
    ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                initializer=_init_pool_worker, initargs=(list(sys.path),))
    try:
        futures = {ex.submit(_pool_task, t, q): t for t in tasks}
        pending = set(futures)
        while pending:
            done, pending = cf.wait(pending, timeout=0.1, return_when=cf.FIRST_COMPLETED)
            _drain(q, bars)
            for f in done:
                t = futures[f]
                exc = f.exception()
                if exc is not None:
                    errors[t.run_id] = f"{type(exc).__name__}: {exc}"
                bars.finished(t.run_id, exc is None)
        _drain(q, bars)
    except BaseException:
        for p in list(getattr(ex, "_processes", {}).values()):  # our own workers
            p.terminate()
        raise
    finally:
        ex.shutdown(wait=True, cancel_futures=True)
        if manager is not None:
            manager.shutdown()


def _run_dask(tasks: list[Task], scheduler: Any, bars: _Bars, errors: dict) -> None:
    import distributed

    own = not isinstance(scheduler, distributed.Client)
    try:
        client = distributed.Client(scheduler, timeout="30s") if own else scheduler
    except OSError as e:
        raise SweepRunError(f"cannot reach the Dask scheduler {scheduler!r}: {e}") from None
    q = None
    try:
        qname = f"study-progress-{uuid.uuid4().hex}" if bars.enabled else None
        if qname is not None:
            q = distributed.Queue(qname, client=client)
        futures = {client.submit(_dask_task, t, qname, key=f"study-{t.kind}-{t.run_id}-{uuid.uuid4().hex[:8]}",
                                 pure=False): t for t in tasks}
        pending = set(futures)
        while pending:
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
                    errors[t.run_id] = f"{type(e).__name__}: {e}"
                    ok = False
                bars.finished(t.run_id, ok)
            if pending:
                time.sleep(0.1)
    finally:
        if q is not None:
            try:
                q.close()
            except Exception:
                pass
        if own:
            client.close()


def run_sweep(sweep_or_specs: Sweep | Iterable[RunSpec], store: Store | str | os.PathLike = "results",
              scheduler: Any = None, workers: int | None = None, progress: bool = True,
              torch_threads: int | None = 1) -> SweepResults:
    """Results of every run in spec order; missing runs are computed, cached ones loaded.

    ``scheduler="tcp://host:port"`` (or a distributed.Client) runs on Dask, and
    the store root must then be a filesystem the workers share; ``workers=0``
    runs in this process; otherwise a spawn process pool of ``workers`` (default
    min(cpu count, missing runs)). ``torch_threads`` is set in pool and Dask
    workers (None leaves it alone); the serial path never changes it.
    """
    t0 = time.perf_counter()
    store = store if isinstance(store, Store) else Store(store)
    name = sweep_or_specs.name if isinstance(sweep_or_specs, Sweep) else ""
    specs: Sequence[RunSpec] = list(sweep_or_specs.runs if isinstance(sweep_or_specs, Sweep) else sweep_or_specs)
    results: list[Result | None] = []
    first: dict[tuple[str, str], int] = {}  # (kind, hash) -> first index; duplicates run once
    missing: list[int] = []
    for i, spec in enumerate(specs):
        r = store.get(spec.kind, spec.config)
        results.append(r)
        if r is None:
            k = (spec.kind, store.key(spec.kind, spec.config))
            if k not in first:
                first[k] = i
                missing.append(i)
    n_cached = sum(r is not None for r in results)

    errors: dict[int, str] = {}
    if missing:
        if scheduler is not None:
            backend = "dask"
        elif workers == 0:
            backend = "serial"
        else:
            backend = "local"
        root = str(store.root.resolve())
        tasks = [Task(i, specs[i].kind, runs_mod.kind(specs[i].kind), specs[i].config, root,
                      specs[i].label, torch_threads if backend != "serial" else None, backend)
                 for i in missing]
        labels = {t.run_id: t.label for t in tasks}
        bars = _Bars(progress, labels, len(tasks), name)
        try:
            if backend == "dask":
                _run_dask(tasks, scheduler, bars, errors)
            elif backend == "serial":
                _run_serial(tasks, bars)
            else:
                n = min(workers or os.cpu_count() or 1, len(tasks))
                _run_pool(tasks, n, bars, errors)
        finally:
            bars.close()

    out = SweepResults()
    for i, spec in enumerate(specs):
        r = results[i]
        if r is None:
            r = store.get(spec.kind, spec.config)
            if r is not None:
                r.cached = False
        if r is not None:
            r.spec = spec
        out.append(r)
    out.name = name
    out.cached = n_cached
    out.computed = len(missing) - len(errors)
    out.wall_seconds = time.perf_counter() - t0
    if errors:
        lines = [f"  {specs[i].label}: {msg}" for i, msg in sorted(errors.items())]
        raise SweepRunError(f"{len(errors)} of {len(missing)} runs failed (the other runs are stored; "
                            f"rerun to complete the sweep):\n" + "\n".join(lines))
    if progress:
        print(out.summary(), flush=True)
    return out
