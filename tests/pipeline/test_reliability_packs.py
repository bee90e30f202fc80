"""Runs stay independent inside a pack and on a pool: per-run locks, a diverging member fails alone, a failed
pack is not replayed, a started run is not re-packed away from its checkpoint, a resumed pack says so, and a
crashed pool worker is named while the other runs go on."""
from __future__ import annotations

import threading

import numpy as np
import pytest
import toykind  # the tests folder is on sys.path (conftest.py)
import yaml
from dying import DiesAfter, Killed

from study.base.config import from_dict
from study.pipeline import scheduling
from study.pipeline.backends import SweepRunError
from study.pipeline.executors import Execution, run_sweep
from study.pipeline.specs import RunSpec
from study.pipeline.sweep import load_sweep
from study.records import checkpoint
from study.records.store import Store
from study.trainers import packing
from study.trainers.dqn import DQNRunConfig, train

HUGE = {"variational": 1e39, "input_scaling": 1e39, "output_scaling": 1e39}  # float32 parameters overflow


def cfg(**kw) -> DQNRunConfig:
    base = {"env": "CartPole-v0", "agents": 1, "seed": 3, "dqn": {"episodes": 2}, "model": {"n_layers": 1}}
    return from_dict(DQNRunConfig, {**base, **kw})


def spec(c: DQNRunConfig, **tags) -> RunSpec:
    return RunSpec("dqn", "g", tags, c)


@pytest.fixture
def pack_all(monkeypatch):
    """Every dqn run estimated alike, so that one worker packs runs of one structure together."""
    monkeypatch.setattr(scheduling, "estimate", lambda s: 1.0)


def records(root):
    return sorted((root / ".partial" / "packs").glob("*.json"))


def test_a_diverging_member_fails_by_its_own_label_and_its_pack_mates_are_stored(tmp_path, pack_all):
    healthy, wild = cfg(), cfg(lr=HUGE)
    specs = [spec(healthy, lr="ok"), spec(wild, lr="huge")]
    assert scheduling.plan(specs, Store(tmp_path / "plan"), workers=0, record=False).packs  # one pack of two
    store = Store(tmp_path / "results")
    with pytest.raises(SweepRunError) as e:
        run_sweep(specs, store, Execution(workers=0, progress=False))
    lines = str(e.value).splitlines()
    assert lines[0].startswith("1 of 2 runs failed (the others are stored)") and len(lines) == 2
    assert lines[1].startswith("  g lr=huge: diverged at step") and "agent 0:" in lines[1] and "packed" not in lines[1]
    r = store.get("dqn", healthy)
    np.testing.assert_array_equal(r["returns"], train(healthy)["returns"])
    assert store.get("dqn", wild) is None and records(store.root) == []  # the failed pack is not replayed
    with pytest.raises(SweepRunError, match=r"1 of 1 runs failed;.*\n  g lr=huge: diverged"):
        run_sweep(specs, store, Execution(workers=0, progress=False))


def test_a_failed_pack_is_never_planned_again_as_recorded(tmp_path, pack_all, monkeypatch):
    specs = [spec(cfg(seed=s), seed=s) for s in (1, 2)]
    store = Store(tmp_path)

    def out_of_memory(pack, progress=None):
        assert records(store.root), "the pack is recorded while it runs"
        raise MemoryError("cannot allocate 3 GiB")

    monkeypatch.setattr(packing.PACK, "execute", out_of_memory)
    with pytest.raises(SweepRunError, match="2 of 2 runs failed") as e:
        run_sweep(specs, store, Execution(workers=0, progress=False))
    assert "out of memory" in str(e.value)
    assert records(store.root) == [] and not list((store.root / checkpoint.PARTIAL_DIR).glob("dqn_pack-*"))


def test_overlapping_sweeps_lock_each_member_run(tmp_path, pack_all):
    """Sweeps that pack [1, 500] and [500, 1000]: the second waits for run 500 and then trains only 1000."""
    c1, c500, c1000 = (cfg(dqn={"episodes": 2, "target_every": t}) for t in (1, 500, 1000))
    store = Store(tmp_path)
    out = {}
    with store.lock("dqn", store.key("dqn", c500)):  # the first sweep computes run 500
        second = threading.Thread(target=lambda: out.update(r=run_sweep([spec(c500, C=500), spec(c1000, C=1000)], store,
                                                                        Execution(workers=0, progress=False))))
        second.start()
        second.join(3.0)
        assert second.is_alive(), "the second sweep waits for run 500"
        first = store.put("dqn", c500, train(c500), {"by": "the first sweep"})
    second.join(300)
    r500, r1000 = out["r"]
    assert r500.key == first.key and r500.meta.get("by") == "the first sweep"  # not computed twice
    assert r1000.meta["packed_members"] == 1
    np.testing.assert_array_equal(r1000["returns"], train(c1000)["returns"])
    assert store.get("dqn", c1) is None


@pytest.fixture
def force_shards(monkeypatch):
    monkeypatch.setattr(scheduling, "estimate", lambda s: 100.0 * s.config.agents)
    monkeypatch.setattr(scheduling, "SHARD_SHARE", 0.3)


def test_a_started_run_is_not_packed_away_from_its_slices_or_checkpoint(tmp_path, force_shards):
    specs = [spec(cfg(agents=2, seed=s), seed=s) for s in (1, 2, 3)]
    store = Store(tmp_path)
    two = scheduling.plan(specs[:2], store, workers=2)  # as --workers 2 planned it: both runs sharded
    assert len(two.shards) == 2 and not two.packs
    own = checkpoint.path_for(store.root, "dqn", specs[2].config)  # run 3 was killed while running alone
    own.parent.mkdir(parents=True)
    own.write_bytes(b"a checkpoint")
    assert scheduling.plan(specs, Store(tmp_path / "fresh"), workers=0, record=False).packs  # fresh: one pack
    one = scheduling.plan(specs, store, workers=0)  # rerun with --workers 0
    assert not one.packs
    assert [(s.config, sl) for s, sl in one.shards] == [(s.config, sl) for s, sl in two.shards]
    assert any(s.kind == "dqn" and s.config == specs[2].config for s in one.specs)


def test_members_of_a_resumed_pack_say_so(tmp_path, pack_all):
    specs = [spec(cfg(seed=s, dqn={"episodes": 3}), seed=s) for s in (1, 2)]
    store = Store(tmp_path)
    (task, _), = scheduling.plan(specs, store, workers=0).packs
    pack = task.config
    with pytest.raises(Killed):  # the pack's task killed midway
        train(packing.stack_config(pack), settings=packing.settings(pack),
              checkpoint=DiesAfter(checkpoint.path_for(store.root, "dqn_pack", pack), 4))
    out = run_sweep(specs, store, Execution(workers=0, progress=False))
    for s, r in zip(specs, out, strict=True):
        assert r.meta.get("resumed") is True and r.meta["packed_members"] == 2
        np.testing.assert_array_equal(r["returns"], train(s.config)["returns"])
    assert records(store.root) == [] and not checkpoint.path_for(store.root, "dqn_pack", pack).parent.exists()


@pytest.fixture
def toy_sweep(tmp_path):
    p = tmp_path / "toy.yaml"
    p.write_text(yaml.safe_dump({"kind": toykind.NAME, "defaults": {"sleep": 0.01, "env": {"steps": 30}},
                                 "groups": {"g": {"vary": {"seed": [0, 1, 2, 3]}}}, "profiles": {"paper": {}}}))
    return load_sweep(p, "paper")


def test_a_pool_worker_that_dies_is_named_and_its_run_retried_once(tmp_path, toy_sweep, monkeypatch, capsys):
    crash = tmp_path / "crash-once"
    crash.touch()
    monkeypatch.setenv(toykind.CRASH_ENV, str(crash))
    out = run_sweep(toy_sweep, Store(tmp_path / "results"), Execution(workers=2, progress=False))
    assert not crash.exists() and out.computed == 4  # a worker died, and every run is stored
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning:")]
    assert len(err) == 1 and "exited with code 13" in err[0] and "pid " in err[0] and "retrying it once" in err[0]
    reference = run_sweep(toy_sweep, Store(tmp_path / "reference"), Execution(workers=0, progress=False))
    for a, b in zip(out, reference, strict=True):
        np.testing.assert_array_equal(a["loss"], b["loss"])


def test_a_run_that_kills_its_worker_twice_fails_alone(tmp_path, toy_sweep, monkeypatch):
    monkeypatch.setenv(toykind.CRASH_SEED_ENV, "2")
    store = Store(tmp_path)
    with pytest.raises(SweepRunError) as e:
        run_sweep(toy_sweep, store, Execution(workers=2, progress=False))
    lines = str(e.value).splitlines()
    assert lines[0].startswith("1 of 4 runs failed (the others are stored)")
    assert lines[1].startswith("  g seed=2: its pool worker (pid ")
    assert lines[1].endswith("exited with code 13, also when retried")
    assert sorted(r.config.seed for r in store.results()) == [0, 1, 3]
