"""Plan a sweep's missing runs for the workers: pack small runs, shard big ones, longest first.

Only kinds that say how (:class:`study.records.kinds.RunKind`: a ``pack_kind``, a ``shard_kind``; the DQN
kinds) are packed or sharded; runs of other kinds, and every run when ``STUDY_SCHEDULE=off``, go to
the workers as written. Runs of one pack group (for DQN its circuit structure,
:func:`study.trainers.packing.structure_key`) are packed into as many stacks as their share of the workers
(at most ``MAX_PACK_AGENTS`` agents each). A run estimated at more than ``SHARD_SHARE`` of one
worker's fair share of the sweep is split into agent slices (for DQN run kind ``dqn_shard``; agent
k draws from (seed, k) whatever the slice) so that the makespan approaches total / workers.
A pack's task stores each member under its own hash (:func:`study.pipeline.tasks.run_task`); shards
are stored as they finish and :meth:`Plan.finish` stores every fully sharded run under its own hash
and drops the derived entries. The slices of a run and the members of a pack are recorded in
``<root>/.partial/``, so that a killed sweep resumes at shard granularity, and a killed pack from its
checkpoint, even where the estimates would now plan differently; a record that cannot be read or
does not fit its run is moved aside, and a run that has a checkpoint or slices of its own is never
packed away from them.
"""
from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..base.calibrate import Estimate
from ..base.config import ConfigError, to_dict
from ..base.errors import one_line
from ..base.fileio import remove, write_json
from ..records import checkpoint
from ..records.digest import store_run
from ..records.kinds import kind as run_kind
from ..records.store import Store
from .specs import RunSpec

SWITCH = "STUDY_SCHEDULE"  # "off": one task per run, as written
MAX_PACK_AGENTS = 80  # past about 40 agents a 4-qubit stack gains little per agent (README, Performance)
SHARD_SHARE = 0.25  # no task above this share of total / workers
SLICES_FILE, PACKS_DIR = "shards.json", "packs"  # in <root>/.partial/<kind>-<hash>/ and <root>/.partial/


@dataclass
class Plan:
    """The tasks to compute (longest first) and how to turn derived results back into runs."""

    specs: list[RunSpec]
    packs: list[tuple[RunSpec, list[RunSpec]]] = field(default_factory=list)  # (pack task, member specs)
    shards: list[tuple[RunSpec, list[RunSpec]]] = field(default_factory=list)  # (run, its slice tasks)

    def finish(self, store: Store) -> None:
        """Drop the records of finished packs and store the merge of fully finished shards."""
        for task, members in self.packs:  # a pack's task stores its members (study.pipeline.executors)
            if all(store.get(s.kind, s.config) is not None for s in members):
                forget_pack(store, task.kind, task.config)
        for spec, slices in self.shards:
            parts = [store.get(s.kind, s.config) for s in slices]
            if any(p is None for p in parts):
                continue
            if store.get(spec.kind, spec.config) is None:
                merged = run_kind(slices[0].kind).merge([p.metrics for p in parts])
                store_run(store, spec.kind, spec.config, merged, _shards_meta(parts))
            for p in parts:
                remove(p.path)
            remove(_slices_file(store, spec).parent)


def _meta(meta: dict) -> dict:
    return {k: meta[k] for k in ("executor", "worker", "torch_threads", "started", "ended", "sweep") if k in meta}


def _shards_meta(parts: Sequence[Any]) -> dict:
    """A sharded run's meta: from its first shard's start to its last shard's end, with each shard's key and
    compute seconds (the trainer's own clock, which a resumed shard carries across restarts)."""
    meta = _meta(parts[0].meta)
    for key, pick in (("started", min), ("ended", max)):
        if all(key in p.meta for p in parts):
            meta[key] = pick(p.meta[key] for p in parts)
    return {**meta, "shards": [p.key for p in parts],
            "shard_seconds": [float(p.metrics["wall_seconds"]) for p in parts]}


def scheduling_on() -> bool:
    """False where STUDY_SCHEDULE=off (one task per run, as written); another value than on or off is a
    ConfigError naming it (checked before any compute by run_sweep)."""
    value = os.environ.get(SWITCH, "on").strip().lower()
    if value not in ("on", "off", ""):
        raise ConfigError(f"{SWITCH}={os.environ[SWITCH]!r}: expected on or off (off: one task per run, as written)")
    return value != "off"


def estimate(spec: RunSpec) -> float:
    """The kind's estimate of a run (a pack or a shard at its own stack size) in seconds; 0 where it has none."""
    try:
        return float(run_kind(spec.kind).estimate_seconds(spec.config) or 0.0)
    except Exception:  # an estimate never stops a sweep: the run itself reports its error, in one line
        return 0.0


def agent_slices(agents: int, shards: int) -> list[tuple[int, int]]:
    """(first, count) of ``shards`` near-equal slices of ``agents`` agents."""
    bounds = np.linspace(0, agents, min(shards, agents) + 1).round().astype(int)
    return [(int(a), int(b - a)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


def _slices_file(store: Store, spec: RunSpec):
    return checkpoint.path_for(store.root, spec.kind, spec.config).with_name(SLICES_FILE)


def read_slices(path, agents: int | None) -> list[tuple[int, int]]:
    """The (first, count) agent slices recorded in ``path``; ValueError unless the record names the run of its
    folder and they are contiguous slices from 0 that cover ``agents`` agents exactly (any number where None)."""
    record = read_json(path)
    run = checkpoint.folder_run(Path(path).parent)
    if not isinstance(record, dict) or set(record) != {"run", "slices"} or record["run"] != run:
        raise ValueError(f"not the agent slices of run {checkpoint.run_name(run)}")
    data = record["slices"]
    ok = isinstance(data, list) and data and all(
        isinstance(x, list) and len(x) == 2 and all(type(v) is int for v in x) for x in data)
    if not ok:
        raise ValueError("not a list of [first, count] agent slices")
    slices = [(a, n) for a, n in data]
    ends = np.cumsum([0] + [n for _, n in slices])
    if any(n < 1 for _, n in slices) or [a for a, _ in slices] != ends[:-1].tolist():
        raise ValueError(f"slices {slices} are not contiguous from agent 0")
    if agents is not None and ends[-1] != agents:
        raise ValueError(f"slices {slices} cover {ends[-1]} agents, the run has {agents}")
    return slices


def shard_specs(store: Store, spec: RunSpec, shards: int, record: bool = True) -> list[RunSpec]:
    """The slice tasks of a run: the ones planned before if a sweep was killed, else ``shards`` new ones
    (recorded in the store unless ``record`` is false). A record that does not fit the run is moved aside."""
    path = _slices_file(store, spec)
    slices = None
    if path.is_file():
        try:
            slices = read_slices(path, spec.config.agents)
        except (OSError, UnicodeDecodeError, ValueError) as e:
            _damaged(path, one_line(e), record)
    if slices is None:
        slices = agent_slices(spec.config.agents, shards)
        if record:
            _record(path.with_name(checkpoint.CONFIG_FILE), {"kind": spec.kind, "config": to_dict(spec.config)})
            _record(path, {"run": checkpoint.folder_run(path.parent), "slices": slices})
    shard = run_kind(run_kind(spec.kind).shard_kind)
    configs = [shard.slice(spec.config, a, n) for a, n in slices]
    return [RunSpec(run_kind(spec.kind).shard_kind, spec.group, {**spec.tags, "agents": f"{c.first_agent}+{c.agents}"},
                    c) for c in configs]


def _record(path: Path, obj: Any) -> None:
    """Write a record of .partial/; one that cannot be written (a full disk) warns and the sweep goes on without it
    (a record, like a checkpoint, is an optimisation: docs/store.md#what-the-store-guarantees)."""
    try:
        write_json(path, obj, sort_keys=True)
    except OSError as e:
        checkpoint.warn(f"{path}: not recorded ({one_line(e)}); the sweep goes on, a rerun plans it again")


def _damaged(path, why: str, record: bool) -> None:
    """A record of .partial/ that cannot be used: moved aside by a sweep, only named by a forecast."""
    if record:
        checkpoint.quarantine(path, why)
    else:
        checkpoint.warn(f"{path}: {why}; not used")


def balance(items: list, weights: Sequence[float], bins: int) -> list[list]:
    """Longest-processing-time assignment of items to ``bins`` bins; each bin keeps the items' order."""
    loads, out = [0.0] * bins, [[] for _ in range(bins)]
    for i in sorted(range(len(items)), key=lambda i: -weights[i]):
        b = loads.index(min(loads))
        out[b].append(i)
        loads[b] += weights[i]
    return [[items[i] for i in sorted(b)] for b in out if b]


def _packs(specs: list[RunSpec], est: list[float], idx: list[int], workers: int, total: float) -> list[list[int]]:
    """Split one structure group into as many packs as its share of the workers (and the agent cap)."""
    agents = sum(specs[i].config.agents for i in idx)
    share = sum(est[i] for i in idx) / total
    n = max(math.ceil(agents / MAX_PACK_AGENTS), min(len(idx), max(1, round(workers * share))))
    if n >= len(idx):
        return [[i] for i in idx]
    return balance(idx, [est[i] for i in idx], n)


def plan(specs: Sequence[RunSpec], store: Store, workers: int | None, record: bool = True) -> Plan:
    """The tasks for the missing runs ``specs`` on ``workers`` workers (0: this process, None: all cores);
    ``record=False`` writes nothing to the store (a forecast)."""
    specs = list(specs)
    kinds = {s.kind: run_kind(s.kind) for s in specs}
    if not scheduling_on() or not any(k.pack_kind or k.shard_kind for k in kinds.values()):
        return Plan(specs)
    n_workers = 1 if workers == 0 else max(1, workers or os.cpu_count() or 1)
    est = [estimate(s) for s in specs]
    total = sum(est) or 1.0
    out, todo = Plan([]), []
    buckets = _recorded_packs(store, specs, record)  # packs of an interrupted sweep: their checkpoints still match
    taken = {i for b in buckets for i in b}
    groups: dict[tuple[str, str], list[int]] = {}
    for i, s in enumerate(specs):
        if i in taken:
            continue
        pack_kind = kinds[s.kind].pack_kind
        if pack_kind and _started_alone(store, s):
            buckets.append([i])
        elif pack_kind:
            groups.setdefault((pack_kind, run_kind(pack_kind).group(s.config)), []).append(i)
        else:
            todo.append((s, est[i]))
    for idx in groups.values():
        buckets += _packs(specs, est, idx, n_workers, total)
    for bucket in buckets:
        if len(bucket) > 1:
            todo.append(_pack(out, store, [specs[i] for i in bucket], sum(est[i] for i in bucket), record))
        else:
            todo += _shard(out, store, specs[bucket[0]], est[bucket[0]], SHARD_SHARE * total / n_workers,
                           n_workers > 1, record)
    todo = [(s, e) for s, e in todo if s in specs or store.get(s.kind, s.config) is None]  # derived: not done yet
    out.specs = [s for s, _ in sorted(todo, key=lambda t: -t[1])]
    return out


def _pack_record(store: Store, kind: str, pack: Any):
    return store.root / checkpoint.PARTIAL_DIR / PACKS_DIR / f"{store.key(kind, pack)}.json"


def read_json(path) -> Any:
    """The JSON of a record of .partial/, never through a symbolic link; ValueError naming what is wrong."""
    path = Path(path)
    if path.is_symlink():
        raise ValueError("a symbolic link (never followed)")
    try:
        return json.loads(path.read_text())
    except RecursionError:
        raise ValueError("nested too deeply") from None


def read_pack_record(path) -> list[str]:
    """The member keys recorded in a pack record; ValueError unless it is a list of run keys."""
    keys = read_json(path)
    if not (isinstance(keys, list) and keys and all(isinstance(k, str) and re.fullmatch("[0-9a-f]{16}", k)
                                                    for k in keys)):
        raise ValueError("not a list of run keys")
    return keys


def _recorded_packs(store: Store, specs: list[RunSpec], record: bool) -> list[list[int]]:
    """Packs planned by an earlier sweep whose members are all still missing (indices into specs); a record
    that cannot be read, or is not the pack of its members, is moved aside."""
    folder = store.root / checkpoint.PARTIAL_DIR / PACKS_DIR
    if not folder.is_dir():
        return []
    index = {store.key(s.kind, s.config): i for i, s in enumerate(specs) if run_kind(s.kind).pack_kind}
    out, used = [], set()
    for f in sorted(folder.glob("*.json")):
        try:
            members = [index.get(k) for k in read_pack_record(f)]
            if None in members:
                continue
            pack_kind = run_kind(specs[members[0]].kind).pack_kind
            pack = run_kind(pack_kind).pack([specs[i].config for i in members])
            if store.key(pack_kind, pack) != f.stem:
                raise ValueError("its members are not the pack it is named after")
        except (OSError, UnicodeDecodeError, ValueError) as e:
            _damaged(f, one_line(e), record)
            continue
        if not used & set(members):
            out.append(members)
            used |= set(members)
    return out


@dataclass(frozen=True)
class PackSpec(RunSpec):
    """The task of a pack: a run spec that also carries its members' labels and kind (a failing member is
    named by its own label)."""

    members: tuple[str, ...] = ()
    member_kind: str = ""


def forget_pack(store: Store, kind: str, pack: Any) -> None:
    """Drop a pack's record and checkpoint: it finished, or it failed and must not be planned again as it was."""
    remove(_pack_record(store, kind, pack))
    remove(checkpoint.path_for(store.root, kind, pack).parent)


def _pack(out: Plan, store: Store, members: list[RunSpec], est: float, record: bool) -> tuple:
    """The pack task of ``members``, recorded so that a rerun packs them the same way and resumes it."""
    pack_kind = run_kind(members[0].kind).pack_kind
    task = PackSpec(pack_kind, members[0].group, {"packed": len(members)},
                    run_kind(pack_kind).pack([s.config for s in members]), tuple(s.label for s in members),
                    members[0].kind)
    out.packs.append((task, members))
    if record:
        _record(_pack_record(store, task.kind, task.config), [store.key(s.kind, s.config) for s in members])
    return task, est


def _started_alone(store: Store, spec: RunSpec) -> bool:
    """A run with a checkpoint or agent slices of its own: planned alone again, so that it resumes from them."""
    own = checkpoint.path_for(store.root, spec.kind, spec.config)
    return own.is_file() or own.with_name(SLICES_FILE).is_file()


def _shard(out: Plan, store: Store, spec: RunSpec, est: float, cap: float, parallel: bool,
           record: bool) -> list[tuple]:
    """The run itself, or its agent slices where it is too big for one task (or was sliced before)."""
    planned = _slices_file(store, spec).is_file()
    if not run_kind(spec.kind).shard_kind or (not planned and not (parallel and est > cap and spec.config.agents >= 2)):
        return [(spec, est)]
    slices = shard_specs(store, spec, math.ceil(est / cap), record)
    out.shards.append((spec, slices))
    return [(s, est * s.config.agents / spec.config.agents) for s in slices]


def forecast(specs: Sequence[RunSpec], store: Store, workers: int | None) -> tuple[Any, int]:
    """(makespan, tasks) of the plan for the missing runs ``specs``: longest task first to the least
    loaded worker, as the local pool hands them out. The makespan is a :class:`study.base.calibrate.Estimate`."""
    tasks = plan(specs, store, workers, record=False).specs
    loads = [0.0] * max(1, min(1 if workers == 0 else workers or os.cpu_count() or 1, len(tasks)))
    for seconds in sorted((estimate(t) for t in tasks), reverse=True):
        loads[loads.index(min(loads))] += seconds
    return Estimate(max(loads)), len(tasks)


def schedule(specs: Sequence[RunSpec], store: Store, workers: int | None,
             compute: Callable[[list[RunSpec]], None]) -> None:
    """Plan the missing runs ``specs``, ``compute`` the planned tasks, then store what they finished."""
    p = plan(specs, store, workers)
    try:
        if p.specs:
            compute(p.specs)
    finally:
        p.finish(store)


