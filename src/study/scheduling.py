"""Plan a sweep's missing runs for the workers: pack small DQN runs, shard big ones, longest first.

Runs of other kinds, and every run when ``STUDY_SCHEDULE=off``, go to the workers as written.
DQN runs of one circuit structure (:func:`study.packing.structure_key`) are packed into as many
stacks as their share of the workers (at most ``MAX_PACK_AGENTS`` agents each). A DQN run
estimated at more than ``SHARD_SHARE`` of one worker's fair share of the sweep is split into agent
slices (run kind ``dqn_shard``; agent k draws from (seed, k) whatever the slice) so that the
makespan approaches total / workers. Derived runs are stored as they finish; :meth:`Plan.finish`
then stores every member of a pack and every fully sharded run under its own hash and drops the
derived entries. The slices of a run and the members of a pack are recorded in ``<root>/.partial/``,
so that a killed sweep resumes at shard granularity, and a killed pack from its checkpoint, even
where the estimates would now plan differently.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Sequence

import numpy as np

from . import checkpoint, runs
from .digest import store_run
from .fileio import remove, write_json
from .runs import Metrics
from .store import Store
from .sweep import RunSpec

SWITCH = "STUDY_SCHEDULE"  # "off": one task per run, as written
MAX_PACK_AGENTS = 80  # past about 40 agents a 4-qubit stack gains little per agent (README, Performance)
SHARD_SHARE = 0.25  # no task above this share of total / workers


@dataclass
class Plan:
    """The tasks to compute (longest first) and how to turn derived results back into runs."""

    specs: list[RunSpec]
    packs: list[tuple[Any, list[RunSpec]]] = field(default_factory=list)  # (PackConfig, member specs)
    shards: list[tuple[RunSpec, list[Any]]] = field(default_factory=list)

    def finish(self, store: Store) -> None:
        """Store the members of finished packs and the merge of fully finished shards."""
        if self.packs:
            from . import packing  # imports torch: only where there are packs
        for pack, members in self.packs:
            r = store.get("dqn_pack", pack)
            if r is None:
                continue
            for spec, metrics in zip(members, packing.split(pack, r.metrics), strict=True):
                if store.get("dqn", spec.config) is None:
                    store_run(store, "dqn", spec.config, metrics, {**_meta(r.meta), "packed_in": r.key,
                                                            "packed_members": len(members)})
            remove(r.path)
            remove(_pack_record(store, pack))
        for spec, slices in self.shards:
            parts = [store.get("dqn_shard", c) for c in slices]
            if any(p is None for p in parts):
                continue
            if store.get("dqn", spec.config) is None:
                merged = merge_agents([p.metrics for p in parts])
                store_run(store, "dqn", spec.config, merged, _shards_meta(parts))
            for p in parts:
                remove(p.path)
            remove(_slices_file(store, spec.config).parent)


def _meta(meta: dict) -> dict:
    return {k: meta[k] for k in ("executor", "worker", "torch_threads", "started", "ended") if k in meta}


def _shards_meta(parts: Sequence[Any]) -> dict:
    """A sharded run's meta: from its first shard's start to its last shard's end, with each shard's key and
    compute seconds (the trainer's own clock, which a resumed shard carries across restarts)."""
    meta = _meta(parts[0].meta)
    for key, pick in (("started", min), ("ended", max)):
        if all(key in p.meta for p in parts):
            meta[key] = pick(p.meta[key] for p in parts)
    return {**meta, "shards": [p.key for p in parts],
            "shard_seconds": [float(p.metrics["wall_seconds"]) for p in parts]}


def merge_agents(parts: Sequence[Metrics]) -> Metrics:
    """One run's metrics from its agent slices, in order: rows concatenated, per-step series NaN-padded."""
    from .packing import is_series
    out: Metrics = {}
    for name in parts[0]:
        values = [np.asarray(p[name]) for p in parts]
        if values[0].ndim == 0:
            out[name] = np.array(sum(v for v in values))  # wall_seconds: the compute time of all slices
        elif is_series(name):
            width = max(v.shape[1] for v in values)
            out[name] = np.concatenate([np.pad(v, ((0, 0), (0, width - v.shape[1])), constant_values=np.nan)
                                        for v in values])
        else:
            out[name] = np.concatenate(values)
    return out


def estimate(spec: RunSpec) -> float:
    """The kind's estimate of a run in seconds; 0 where a kind has none."""
    try:
        fn = runs.kind(spec.kind).load("estimate")
    except AttributeError:
        return 0.0
    try:
        return float(fn(spec.config))
    except Exception:  # an estimate never stops a sweep: the run itself reports its error, in one line
        return 0.0


def agent_slices(agents: int, shards: int) -> list[tuple[int, int]]:
    """(first, count) of ``shards`` near-equal slices of ``agents`` agents."""
    bounds = np.linspace(0, agents, min(shards, agents) + 1).round().astype(int)
    return [(int(a), int(b - a)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


def _slices_file(store: Store, config: Any):
    return checkpoint.path_for(store.root, "dqn", config).with_name("shards.json")


def shard_configs(store: Store, config: Any, shards: int, record: bool = True) -> list[Any]:
    """The slice configs of a run: the ones planned before if a sweep was killed, else ``shards`` new ones
    (recorded in the store unless ``record`` is false)."""
    path = _slices_file(store, config)
    if path.is_file():
        slices = json.loads(path.read_text())
    else:
        slices = agent_slices(config.agents, shards)
        if record:
            write_json(path, slices)
    return [replace(config, first_agent=config.first_agent + a, agents=n) for a, n in slices]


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
    if os.environ.get(SWITCH, "").lower() == "off" or not any(s.kind == "dqn" for s in specs):
        return Plan(specs)
    from . import packing  # imports torch: only for sweeps with DQN runs
    n_workers = 1 if workers == 0 else max(1, workers or os.cpu_count() or 1)
    est = [estimate(s) for s in specs]
    total = sum(est) or 1.0
    out, todo = Plan([]), []
    buckets = _recorded_packs(store, specs)  # packs of an interrupted sweep: their checkpoints still match
    taken = {i for b in buckets for i in b}
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(specs):
        if i in taken:
            continue
        if s.kind == "dqn":
            groups.setdefault(packing.structure_key(s.config), []).append(i)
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
    todo = [(s, e) for s, e in todo if s.kind == "dqn" or store.get(s.kind, s.config) is None]
    out.specs = [s for s, _ in sorted(todo, key=lambda t: -t[1])]
    return out


def _pack_record(store: Store, pack: Any):
    return store.root / checkpoint.PARTIAL_DIR / "packs" / f"{store.key('dqn_pack', pack)}.json"


def _recorded_packs(store: Store, specs: list[RunSpec]) -> list[list[int]]:
    """Packs planned by an earlier sweep whose members are all still missing (indices into specs)."""
    folder = store.root / checkpoint.PARTIAL_DIR / "packs"
    if not folder.is_dir():
        return []
    index = {store.key(s.kind, s.config): i for i, s in enumerate(specs) if s.kind == "dqn"}
    out, used = [], set()
    for f in sorted(folder.glob("*.json")):
        members = [index.get(k) for k in json.loads(f.read_text())]
        if None not in members and not used & set(members):
            out.append(members)
            used |= set(members)
    return out


def _pack(out: Plan, store: Store, members: list[RunSpec], est: float, record: bool) -> tuple:
    """The pack task of ``members``, recorded so that a rerun packs them the same way and resumes it."""
    from . import packing

    pack = packing.PackConfig(tuple(s.config for s in members))
    out.packs.append((pack, members))
    if record:
        write_json(_pack_record(store, pack), [store.key("dqn", s.config) for s in members])
    return RunSpec("dqn_pack", members[0].group, {"packed": len(members)}, pack), est


def _shard(out: Plan, store: Store, spec: RunSpec, est: float, cap: float, parallel: bool,
           record: bool) -> list[tuple]:
    """The run itself, or its agent slices where it is too big for one task (or was sliced before)."""
    c = spec.config
    planned = _slices_file(store, c).is_file()
    if not planned and not (parallel and est > cap and c.agents >= 2):
        return [(spec, est)]
    slices = shard_configs(store, c, math.ceil(est / cap), record)
    out.shards.append((spec, slices))
    return [(RunSpec("dqn_shard", spec.group, {**spec.tags, "agents": f"{s.first_agent}+{s.agents}"}, s),
             est * s.agents / c.agents) for s in slices]


def task_estimate(spec: RunSpec) -> float:
    """Estimated seconds of one planned task: a pack and a shard are calibrated at their own stack size."""
    if spec.kind == "dqn_pack":
        from . import packing

        return packing.estimate_seconds(spec.config)
    return estimate(spec)


def forecast(specs: Sequence[RunSpec], store: Store, workers: int | None) -> tuple[Any, int]:
    """(makespan, tasks) of the plan for the missing runs ``specs``: longest task first to the least
    loaded worker, as the local pool hands them out. The makespan is a :class:`study.calibrate.Estimate`."""
    from .calibrate import Estimate

    tasks = plan(specs, store, workers, record=False).specs
    loads = [0.0] * max(1, min(1 if workers == 0 else workers or os.cpu_count() or 1, len(tasks)))
    for seconds in sorted((task_estimate(t) for t in tasks), reverse=True):
        loads[loads.index(min(loads))] += seconds
    return Estimate(max(loads)), len(tasks)


def run(specs: Sequence[RunSpec], store: Store, workers: int | None,
        compute: Callable[[list[RunSpec]], None]) -> None:
    """Plan the missing runs ``specs``, ``compute`` the planned tasks, then store what they finished."""
    p = plan(specs, store, workers)
    try:
        if p.specs:
            compute(p.specs)
    finally:
        p.finish(store)
