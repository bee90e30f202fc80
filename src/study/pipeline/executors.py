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

import contextlib
import os
import time
import uuid
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

from ..base.calibrate import fmt_seconds
from ..base.errors import RunsFailed, one_line
from ..records import checkpoint, kinds
from ..records.preflight import check_runs
from ..records.results import Result
from ..records.store import Store
from . import scheduling
from .backends import (
    SchedulerLost,
    SweepRunError,
    check_workers_see,
    check_workers_versions,
    cluster_threads,
    connected,
    quiet_distributed,
    run_dask,
    run_pool,
    run_serial,
)
from .progress import Bars
from .specs import RunSpec, Sweep
from .tasks import Task


@dataclass(frozen=True)
class Execution:
    """Where and how a sweep's missing runs are computed, one object from the command line or a notebook to the
    backends. None of it enters a run's identity: the device does, so it is a config key, not one of these
    (docs/store.md#device-is-identity)."""

    scheduler: Any = None  # a Dask scheduler address such as "tcp://host:port", or a distributed.Client; None: local
    workers: int | None = None  # local worker processes; None: min(cpu count, missing runs); 0: in this process
    progress: bool = True  # tqdm bars in the terminal, and the closing summary line
    torch_threads: int | None = 1  # set in every worker (and here on the serial path); None leaves it alone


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


def _compute(specs: Sequence[RunSpec], missing: list[int], store: Store, scheduler: Any, execution: Execution,
             name: str, sweep: str = "") -> None:
    """Check, then compute the missing runs on ``scheduler`` (the connected client, or None) as ``execution`` says;
    raise SweepRunError listing every failed run."""
    backend = "dask" if scheduler is not None else "serial" if execution.workers == 0 else "local"
    check_runs([specs[i] for i in missing], store.root, scheduler)
    with contextlib.suppress(OSError):
        store.clean_temp()
    root = str(store.root.resolve())
    tasks = [Task(i, specs[i].kind, kinds.KINDS[specs[i].kind], specs[i].config, root,
                  specs[i].label, execution.torch_threads, backend,
                  getattr(specs[i], "members", ()), getattr(specs[i], "member_kind", ""), sweep)
             for i in missing]
    bars = Bars(execution.progress, {t.run_id: t.label for t in tasks}, len(tasks), name)
    errors: dict[int, BaseException | str] = {}
    cause = None
    try:
        if backend == "dask":
            run_dask(tasks, scheduler, bars, errors)
        elif backend == "serial":
            cause = run_serial(tasks, bars, errors)
        else:
            run_pool(tasks, min(execution.workers or os.cpu_count() or 1, len(tasks)), bars, errors)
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
              execution: Execution | None = None) -> SweepResults:
    """Results of every run in spec order; missing runs are computed as ``execution`` says, cached ones loaded.

    ``Execution(scheduler="tcp://host:port")`` (or a distributed.Client) runs on Dask, and the store root must
    then be a filesystem the workers share; ``workers=0`` runs in this process; otherwise a spawn process pool of
    ``workers`` (default min(cpu count, missing runs)). ``torch_threads`` is set in pool and Dask workers and, for
    the sweep's duration, in this process on the serial path (small circuits run many times slower on all cores).
    Failed runs raise one SweepRunError (one line per run) after the others finished. None: ``Execution()``.
    """
    execution = execution or Execution()
    scheduler, workers = execution.scheduler, execution.workers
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
        with quiet_distributed(scheduler is not None), connected(scheduler) as client:
            slots = workers if client is None else cluster_threads(client)  # what packs and shards divide
            if client is not None:
                check_workers_see(client, store.root.resolve())
                check_workers_versions(client)
            try:
                scheduling.schedule([specs[i] for i in missing], store, slots, lambda todo: _compute(  # packs, shards
                    todo, list(range(len(todo))), store, client, execution, name, sweep))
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
    if execution.progress:
        print(out.summary(), flush=True)
    return out
