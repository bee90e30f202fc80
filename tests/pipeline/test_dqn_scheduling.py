"""Scheduling DQN runs: agent shards merge into the unsplit run, packs split into their members,
a killed sweep resumes at shard granularity, and the plan balances the workers."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from study.base.config import from_dict
from study.pipeline import scheduling
from study.pipeline.executors import Execution, run_sweep
from study.pipeline.specs import RunSpec
from study.records.store import Store
from study.trainers.dqn import DQN_SHARD, DQNRunConfig, train

MODEL = {"n_layers": 2, "precision": "complex128"}
EXACT = ("returns", "lengths", "epsilon", "solved_episode", "agent_steps", "train_env_step")
CLOSE = ("loss", "grad_norm_total", "grad_norm_variational")


def cfg(**kw) -> DQNRunConfig:
    base = {"env": "CartPole-v0", "agents": 4, "seed": 7, "dqn": {"episodes": 3}, "model": MODEL}
    return from_dict(DQNRunConfig, {**base, **kw})


def spec(c: DQNRunConfig, **tags) -> RunSpec:
    return RunSpec("dqn", "CartPole-v0", tags, c)


def assert_equal_runs(got, want):
    assert set(got) == set(want)
    for key in EXACT:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    for key in CLOSE:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-9, atol=1e-12, err_msg=key)


def serial(store):
    return lambda todo: run_sweep(todo, store, Execution(workers=0, progress=False))


@pytest.fixture
def force_shards(monkeypatch):
    monkeypatch.setattr(scheduling, "estimate", lambda s: 100.0 * getattr(s.config, "agents", 1))
    monkeypatch.setattr(scheduling, "SHARD_SHARE", 0.3)


def test_merged_shards_equal_the_unsplit_run():
    whole = train(cfg())
    parts = [train(cfg(first_agent=a, agents=n)) for a, n in scheduling.agent_slices(4, 3)]
    assert [p["returns"].shape[0] for p in parts] == [1, 2, 1]
    assert_equal_runs(DQN_SHARD.merge(parts), whole)


def test_sharded_sweep_stores_the_unsplit_result_and_resumes_by_shard(tmp_path, force_shards):
    store, c = Store(tmp_path), cfg()
    p = scheduling.plan([spec(c)], store, workers=2)
    assert [s.kind for s in p.specs] == ["dqn_shard"] * 4 and len(p.shards) == 1
    # A sweep killed after its first shard: that shard is stored, the run is not.

    def first_then_killed(todo):
        serial(store)(todo[:1])
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        scheduling.schedule([spec(c)], store, 2, first_then_killed)
    assert store.get("dqn", c) is None and len(list(store.results("dqn_shard"))) == 1
    done = []
    scheduling.schedule([spec(c)], store, 2, lambda todo: (done.append(len(todo)), serial(store)(todo)))
    assert done == [3]  # the stored shard is not recomputed
    assert_equal_runs(store.get("dqn", c).metrics, train(c))
    meta = store.get("dqn", c).meta
    assert list(store.results("dqn_shard")) == [] and len(meta["shards"]) == len(meta["shard_seconds"]) == 4
    assert sum(meta["shard_seconds"]) == pytest.approx(float(store.get("dqn", c).metrics["wall_seconds"]))


def test_a_sharded_run_spans_all_its_shards():
    """Shards run in any order and across restarts: the run starts with the earliest and ends with the latest."""
    part = lambda key, started, ended, s: SimpleNamespace(  # noqa: E731
        key=key, meta={"started": started, "ended": ended, "executor": "local"}, metrics={"wall_seconds": s})
    meta = scheduling._shards_meta([part("a", "2026-01-02T10:00", "2026-01-02T11:00", 3600.0),
                                    part("b", "2026-01-01T09:00", "2026-01-01T09:30", 1800.0),
                                    part("c", "2026-01-02T10:05", "2026-01-02T12:00", 6900.0)])
    assert (meta["started"], meta["ended"]) == ("2026-01-01T09:00", "2026-01-02T12:00")
    assert meta["shards"] == ["a", "b", "c"] and meta["shard_seconds"] == [3600.0, 1800.0, 6900.0]


def test_packed_sweep_stores_each_member_as_if_alone(tmp_path, monkeypatch):
    store = Store(tmp_path)
    members = [cfg(agents=2, dqn={"episodes": 3, "target_every": t}) for t in (1, 4)] + [cfg(agents=1, seed=9)]
    monkeypatch.setattr(scheduling, "estimate", lambda s: 1.0)
    out = run_sweep([spec(m, C=i) for i, m in enumerate(members)], store, Execution(workers=0, progress=False))
    assert out.computed == 3
    for m, r in zip(members, out, strict=True):
        assert r.meta["packed_in"] and r.meta["packed_members"] == 3
        assert_equal_runs(r.metrics, train(m))
    assert list(store.results("dqn_pack")) == []


def test_plan_balances_qubit_scaling_like_sweeps(tmp_path, monkeypatch):
    # One 10-agent run per circuit size with cost ~ 2^size (as qubit_scaling's 2^n): the largest run
    # is most of the sweep; different sizes never share a pack.
    sizes = (1, 2, 3, 4, 5, 6)
    cost = {L: 4.0**L for L in sizes}
    specs = [spec(cfg(agents=10, model={**MODEL, "n_layers": L})) for L in sizes]
    task_cost = lambda s: cost[s.config.model.n_layers] * s.config.agents / 10  # noqa: E731
    monkeypatch.setattr(scheduling, "estimate", task_cost)
    workers = 2
    p = scheduling.plan(specs, Store(tmp_path), workers)
    assert not p.packs and 6 in [s.config.model.n_layers for s, _ in p.shards]
    loads = [0.0] * workers
    for s in p.specs:  # the pool hands tasks out in order, longest first
        loads[loads.index(min(loads))] += task_cost(s)
    assert max(loads) <= 1.2 * sum(cost.values()) / workers
    assert sum(s.config.agents for s in p.specs) == 60


def test_forecast_writes_nothing_and_counts_planned_tasks(tmp_path, force_shards):
    store = Store(tmp_path)
    specs = [spec(cfg()), spec(cfg(seed=8, agents=2, model={**MODEL, "n_layers": 1}))]
    span, tasks = scheduling.forecast(specs, store, 2)
    assert tasks == 4 + 2 and span.low < span < span.high
    assert not any(tmp_path.rglob("*"))  # no shard plan recorded by a forecast
    assert span == pytest.approx(300.0)  # six one-agent tasks of 100 s on 2 workers


def test_local_pool_runs_shards_and_packs_like_one_process(tmp_path, force_shards, monkeypatch):
    big = cfg(model={**MODEL, "n_layers": 1})  # its own structure: sharded
    small = [cfg(agents=1, seed=s, dqn={"episodes": 2, "target_every": 2 + s}) for s in (1, 2, 3)]  # packed
    specs = [spec(big, run="big")] + [spec(c, run=i) for i, c in enumerate(small)]
    monkeypatch.setattr(scheduling, "estimate", lambda s: 100.0 * s.config.agents if s.config.agents > 1 else 1.0)
    p = scheduling.plan(specs, Store(tmp_path / "plan"), workers=2)
    assert sorted(s.kind for s in p.specs) == ["dqn_pack"] + ["dqn_shard"] * 4
    out = run_sweep(specs, Store(tmp_path / "pool"), Execution(workers=2, progress=False))
    assert out.computed == 4
    for s, r in zip(specs, out, strict=True):
        assert_equal_runs(r.metrics, train(s.config))


def test_an_interrupted_pack_is_planned_again_as_it_was(tmp_path, monkeypatch):
    store = Store(tmp_path)
    members = [spec(cfg(agents=1, seed=s), run=s) for s in range(4)]
    monkeypatch.setattr(scheduling, "estimate", lambda s: 1.0)
    first = scheduling.plan(members, store, workers=2)
    assert [len(m) for _, m in first.packs] == [2, 2]
    # Later estimates would pack differently (one pack of four); the recorded packs win.
    monkeypatch.setattr(scheduling, "estimate", lambda s: 1.0 if s.config.seed else 100.0)
    fresh = scheduling.plan(members, Store(tmp_path / "fresh"), workers=2, record=False)
    assert [p for p, _ in fresh.packs] != [p for p, _ in first.packs]
    again = scheduling.plan(members, store, workers=2)
    assert [p for p, _ in again.packs] == [p for p, _ in first.packs]
    assert [p for p, _ in scheduling.plan(members, store, workers=2, record=False).packs] == [
        p for p, _ in first.packs]


def test_dask_runs_shards_like_one_process(tmp_path, force_shards):
    distributed = pytest.importorskip("distributed")
    c = cfg(agents=3, model={**MODEL, "n_layers": 1})
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        (r,) = run_sweep([spec(c)], Store(tmp_path), Execution(scheduler=cluster.scheduler_address, progress=False))
    assert len(r.meta["shards"]) == 3
    assert_equal_runs(r.metrics, train(c))


def test_dask_plans_for_the_cluster_threads_not_this_machines_cores(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    from study.pipeline import backends

    seen, opened, plan_schedule = [], [], scheduling.schedule
    monkeypatch.setattr(scheduling, "schedule", lambda specs, store, workers, compute: (
        seen.append(workers), plan_schedule(specs, store, workers, compute))[1])
    with distributed.LocalCluster(n_workers=3, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        assert backends.cluster_threads(cluster.scheduler_address) == 3

        class Counted(distributed.Client):
            def __init__(self, *args, **kwargs):
                opened.append(args)
                super().__init__(*args, **kwargs)

        monkeypatch.setattr(distributed, "Client", Counted)
        (r,) = run_sweep([spec(cfg())], Store(tmp_path),
                         Execution(scheduler=cluster.scheduler_address, workers=1, progress=False))
    assert seen == [3] and r.metrics["returns"].shape[0] == cfg().agents
    assert len(opened) == 1, "one client sizes and runs the sweep"
