"""One task on a worker: a run executed (resumed from its checkpoint if it has one) and stored under its hash, or
a pack of runs trained as one stack and each member stored as if it ran alone. Every backend runs
:func:`run_task`.
"""
from __future__ import annotations

import contextlib
import os
import socket
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any, Callable

from ..base.errors import DivergedError, RunsFailed, one_line
from ..base.fileio import remove
from ..records import checkpoint, kinds
from ..records.digest import store_run
from ..records.preflight import check_worker
from ..records.store import Store, environment_meta
from . import scheduling

PROGRESS_INTERVAL_S = 0.25  # workers send at most this often per run (plus the final update)


@dataclass(frozen=True)
class Task:
    """What a worker needs for one run; carries the kind's registry entry for kinds added at runtime."""

    run_id: int
    kind: str
    entry: str  # the kind's kinds.KINDS entry, "module:object"
    config: Any
    root: str
    label: str
    torch_threads: int | None
    backend: str
    members: tuple[str, ...] = ()  # a pack's member labels: a failing member is reported by its own
    member_kind: str = ""  # a pack's members' kind
    sweep: str = ""  # the sweep that computes it, recorded in meta.json: what it computed, not waited for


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
    kinds.register(task.kind, task.entry)  # a fresh worker process learns the kinds its tasks carry
    set_torch_threads(task.torch_threads)
    execute = kinds.kind(task.kind).execute  # imports the kind (and torch, if it uses it)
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
    metrics, resumed = checkpoint.checkpointed(task.root, task.kind, config, execute, progress)  # resumes a killed run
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

    packs, member_kind = kinds.kind(task.kind), task.member_kind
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
