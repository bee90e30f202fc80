"""Damaged files under <root>/.partial/ and damaged digests: named once, moved aside, never fatal; store check
sees them; a failed checkpoint save, a stray file, a lock held by another sweep, a read-only store."""
from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil

import numpy as np
import pytest
import toykind  # the tests folder is on sys.path (conftest.py)
from dying import DiesAfter, Killed

from study.base.config import from_dict, to_dict
from study.cli import main
from study.pipeline import scheduling
from study.pipeline.specs import RunSpec
from study.pipeline.tasks import Task, run_task
from study.records import checkpoint
from study.records import store as store_mod
from study.records.digest import store_run
from study.records.kinds import KINDS
from study.records.store import Store
from study.trainers.dqn import DQNRunConfig, train


def dqn_cfg(**kw) -> DQNRunConfig:
    base = {"env": "CartPole-v0", "agents": 1, "seed": 5, "dqn": {"episodes": 2}, "model": {"n_layers": 1}}
    return from_dict(DQNRunConfig, {**base, **kw})


def killed_checkpoint(path, config):
    with pytest.raises(Killed):
        train(config, checkpoint=DiesAfter(path, 3))
    assert path.is_file()


def warnings(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("warning:")]


@pytest.fixture(scope="module")
def fresh():
    """The tiny run's metrics, trained without any checkpoint."""
    return train(dqn_cfg())


def _truncate(p):
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


DAMAGE = {
    "truncated": _truncate,
    "garbled": lambda p: p.write_bytes(os.urandom(p.stat().st_size)),
    "empty": lambda p: p.write_bytes(b""),
    "another run's": None,  # a two-agent run's checkpoint under the one-agent run's name
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_damaged_dqn_checkpoint_is_moved_aside_and_the_run_starts_again(tmp_path, capsys, fresh, damage):
    c = dqn_cfg()
    path = checkpoint.path_for(tmp_path, "dqn", c)
    if DAMAGE[damage] is None:
        killed_checkpoint(path, dqn_cfg(agents=2))
    else:
        killed_checkpoint(path, c)
        DAMAGE[damage](path)
    capsys.readouterr()
    run_task(Task(0, "dqn", KINDS["dqn"], c, str(tmp_path), "tiny", 1, "local"))
    (line,) = warnings(capsys.readouterr().err)
    assert str(path) in line and ".quarantine" in line
    (moved,) = (tmp_path / ".quarantine").iterdir()
    assert moved.name.startswith("partial-dqn-") and not path.exists()
    r = Store(tmp_path).get("dqn", c)
    assert not r.meta.get("resumed")
    for key in ("returns", "lengths", "loss"):
        np.testing.assert_array_equal(r[key], fresh[key], err_msg=key)


@pytest.mark.parametrize("damage", ["garbled", "another run's"])
def test_damaged_item_state_is_moved_aside_and_the_run_starts_again(tmp_path, capsys, damage):
    from study.trainers import barren_plateau

    c = from_dict(barren_plateau.BarrenPlateauConfig, {"qubits": [2], "agents": 4, "chunk": 2})
    whole = barren_plateau.execute(c)
    path = checkpoint.path_for(tmp_path, "barren_plateau", c)
    path.parent.mkdir(parents=True)
    if damage == "garbled":
        path.write_bytes(b"\x80\x05 not a pickle")
    else:  # the state of a two-agent run: arrays of the wrong shape
        other = from_dict(barren_plateau.BarrenPlateauConfig, {"qubits": [2], "agents": 2, "chunk": 2})
        with checkpoint.running(tmp_path / "other", "barren_plateau", other, interval_s=0.0) as ck:
            ck.remove = lambda: None  # keep its state
            barren_plateau.execute(other)
        shutil.copy(checkpoint.path_for(tmp_path / "other", "barren_plateau", other), path)
    capsys.readouterr()
    with checkpoint.running(tmp_path, "barren_plateau", c, interval_s=1e9):
        out = barren_plateau.execute(c)
    (line,) = warnings(capsys.readouterr().err)
    assert str(path) in line and ".quarantine" in line
    for key in whole:
        np.testing.assert_array_equal(out[key], whole[key], err_msg=key)


def packable():
    return [RunSpec("dqn", "g", {"C": t}, dqn_cfg(dqn={"episodes": 2, "target_every": t})) for t in (1, 500)]


def test_damaged_pack_record_is_named_and_moved_aside(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(scheduling, "estimate", lambda s: 1.0)
    store = Store(tmp_path)
    folder = tmp_path / checkpoint.PARTIAL_DIR / "packs"
    folder.mkdir(parents=True)
    garbled = folder / "0123456789abcdef.json"
    garbled.write_text('["0123", ')
    keys = [store.key("dqn", s.config) for s in packable()]
    wrong = folder / "fedcba9876543210.json"  # the members' keys under another pack's name
    wrong.write_text(json.dumps(keys))
    p = scheduling.plan(packable(), store, workers=0, record=False)  # study plan: named, left in place
    assert [len(m) for _, m in p.packs] == [2]
    err = warnings(capsys.readouterr().err)
    assert len(err) == 2 and str(garbled) in err[0] and str(wrong) in err[1] and garbled.exists()
    p = scheduling.plan(packable(), store, workers=0)
    assert [len(m) for _, m in p.packs] == [2]
    err = warnings(capsys.readouterr().err)
    assert len(err) == 2 and all(".quarantine" in line for line in err)
    (task, _), = p.packs
    assert sorted(f.name for f in folder.iterdir()) == [f"{store.key(task.kind, task.config)}.json"]


@pytest.mark.parametrize("record", ['[[0, 1], [1, 1], [2, 1]]', "{garbled", '[[0, 1], [2, 1]]'])
def test_agent_slices_that_do_not_fit_the_run_are_moved_aside(tmp_path, capsys, monkeypatch, record):
    monkeypatch.setattr(scheduling, "estimate", lambda s: 100.0 * s.config.agents)
    monkeypatch.setattr(scheduling, "SHARD_SHARE", 0.3)
    store, c = Store(tmp_path), dqn_cfg(agents=2)
    path = scheduling._slices_file(store, RunSpec("dqn", "g", {}, c))
    path.parent.mkdir(parents=True)
    path.write_text(record)
    p = scheduling.plan([RunSpec("dqn", "g", {}, c)], store, workers=2)
    assert sum(s.config.agents for s in p.specs) == 2
    assert [s.config.first_agent for s in p.specs] == [0, 1]
    (line,) = warnings(capsys.readouterr().err)
    assert str(path) in line and ".quarantine" in line
    assert scheduling.read_slices(path, 2) == [(0, 1), (1, 1)]  # planned again and recorded


def _toy_metrics():
    return {"loss": np.ones((2, 3)), "weights": np.zeros((2, 3))}


def _damage_digest(entry):
    """Garble the compressed bytes of digest.npz, leaving its zip directory readable."""
    from study.records import digest

    f = entry / digest.DIGEST_FILE
    data = bytearray(f.read_bytes())
    for i in range(60, min(len(data) // 2, 400)):
        data[i] ^= 0x5A
    f.write_bytes(bytes(data))
    return f


def test_store_check_sees_partial_files_and_digests_and_repair_acts_on_them(tmp_path, capsys):
    from study.trainers import barren_plateau

    store = Store(tmp_path)
    store.put(toykind.NAME, toykind.ToyConfig(seed=1), _toy_metrics())
    dig = store_run(store, toykind.NAME, toykind.ToyConfig(seed=2), _toy_metrics())
    digest_file = _damage_digest(dig.path)
    (tmp_path / toykind.NAME / "notes.txt").write_text("a stray file, not a run")
    c = dqn_cfg(agents=2)
    ck = checkpoint.path_for(tmp_path, "dqn", c)
    killed_checkpoint(ck, dqn_cfg(agents=1))  # another run's agents
    (ck.parent / "config.json").write_text(json.dumps({"kind": "dqn", "config": to_dict(c)}))
    slices = scheduling._slices_file(store, RunSpec("dqn", "g", {}, dqn_cfg(agents=3)))
    slices.parent.mkdir(parents=True)
    slices.write_text("[[0, 1], [1, 1], [2, 1], [3, 1]]")
    (slices.parent / "config.json").write_text(json.dumps({"kind": "dqn", "config": to_dict(dqn_cfg(agents=3))}))
    record = tmp_path / checkpoint.PARTIAL_DIR / "packs" / "0123456789abcdef.json"
    record.parent.mkdir()
    record.write_bytes(b"\xff\xfe")
    bp = from_dict(barren_plateau.BarrenPlateauConfig, {"qubits": [2], "agents": 2, "chunk": 2})
    with checkpoint.running(tmp_path, "barren_plateau", bp, interval_s=0.0) as good:
        good.remove = lambda: None  # an intact item state, as a killed run leaves it
        barren_plateau.execute(bp)
    bad = [ck, slices, record, digest_file]
    capsys.readouterr()
    assert main(["store", "check", "--results", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    for path in bad:
        assert str(path) in out, (path, out)
    assert "notes.txt: not a run (ignored)" in out
    assert "1 intact, 4 damaged" in out and "4 files of runs in progress intact" in out  # config.json too
    assert main(["store", "check", "--repair", "--results", str(tmp_path)]) == 0
    assert not any(p.exists() for p in bad[:3]) and digest_file.exists()
    assert main(["store", "check", "--results", str(tmp_path)]) == 0
    assert "2 intact, 0 damaged" in capsys.readouterr().out
    assert len(list((tmp_path / ".quarantine").iterdir())) == 3


def test_a_stray_file_in_a_kind_folder_is_not_damage(tmp_path, capsys):
    store = Store(tmp_path)
    store.put(toykind.NAME, toykind.ToyConfig(), _toy_metrics())
    (tmp_path / toykind.NAME / "README").write_text("stray")
    assert main(["store", "check", "--results", str(tmp_path)]) == 0
    assert len(list(store.results())) == 1 and (tmp_path / toykind.NAME / "README").exists()


def _fake_dqn_metrics():
    from study.records.store import DQN_ARRAYS

    return {name: np.zeros((1, 2)) for name in DQN_ARRAYS}


def test_an_entry_without_an_array_its_kind_must_have_is_damaged(tmp_path, capsys):
    store, c = Store(tmp_path), dqn_cfg()
    r = store.put("dqn", c, _fake_dqn_metrics())
    arrays = {k: v for k, v in _fake_dqn_metrics().items() if k != "loss"}
    with open(r.path / "metrics.npz", "wb") as f:  # a consistent entry, one array short
        np.savez(f, **arrays)
    meta = json.loads((r.path / "meta.json").read_text())
    meta["metrics_file"] = store_mod.metrics_record(r.path / "metrics.npz")
    (r.path / "meta.json").write_text(json.dumps(meta))
    store_mod._VERIFIED.clear()
    assert main(["store", "check", "--results", str(tmp_path)]) == 1
    assert "lacks loss, which every dqn run holds" in capsys.readouterr().out
    assert store.get("dqn", c) is None
    with pytest.raises(store_mod.StoreError, match="lacks loss"):
        store.put("dqn", c, arrays)


def test_damaged_digest_in_an_entry_is_named_once_and_made_again(tmp_path, capsys):
    from study.records import digest

    store = Store(tmp_path)
    r = store_run(store, toykind.NAME, toykind.ToyConfig(), _toy_metrics())
    f = _damage_digest(r.path)
    with pytest.raises(digest.DigestError, match=str(f)):
        digest.load(f)
    store_mod._VERIFIED.clear()  # as report --export in a new process reads it
    capsys.readouterr()
    arrays = digest.of_result(store.get(toykind.NAME, toykind.ToyConfig()))
    (line,) = warnings(capsys.readouterr().err)
    assert str(f) in line
    np.testing.assert_array_equal(arrays["loss"], _toy_metrics()["loss"])


def test_damaged_exported_digest_names_its_file(tmp_path):
    from study import report
    from study.records import digest

    store = Store(tmp_path / "results")
    r = store.put(toykind.NAME, toykind.ToyConfig(), _toy_metrics())
    spec = RunSpec(toykind.NAME, "g", {}, toykind.ToyConfig())
    folder = tmp_path / "digests"
    folder.mkdir()
    report.export_run(folder, spec, r)
    (npz,) = folder.glob("*.npz")
    data = npz.read_bytes()
    npz.write_bytes(data[:40] + os.urandom(len(data) - 40))
    served = digest.Digests(folder).get(spec)
    with pytest.raises(digest.DigestError, match=str(npz)):
        served.metrics["loss"]
    npz.with_suffix(".json").write_text("{garbled")
    with pytest.raises(digest.DigestError, match=str(npz.with_suffix(".json"))):
        digest.Digests(folder).get(spec)


def test_a_checkpoint_save_that_fails_warns_once_and_training_goes_on(tmp_path, capsys, fresh, monkeypatch):
    import torch

    def disk_full(*a, **k):
        raise RuntimeError("[enforce fail at inline_container.cc:626] . unexpected pos 64 vs 0")

    monkeypatch.setattr(torch, "save", disk_full)
    c = dqn_cfg()
    ck = checkpoint.Checkpoint(checkpoint.path_for(tmp_path, "dqn", c), interval_s=0.0)
    out = train(c, checkpoint=ck)
    (line,) = warnings(capsys.readouterr().err)
    assert "checkpoint not saved" in line and "inline_container" in line and ck.saves == 0
    for key in ("returns", "lengths", "loss"):
        np.testing.assert_array_equal(out[key], fresh[key], err_msg=key)
    assert list(tmp_path.rglob("*.pt")) == [] and not any(p.name.startswith(".tmp") for p in tmp_path.rglob("*"))

    def no_space(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    from study.trainers import barren_plateau

    monkeypatch.setattr(torch, "save", no_space)
    bp = from_dict(barren_plateau.BarrenPlateauConfig, {"qubits": [2, 4], "agents": 2, "chunk": 1})
    with checkpoint.running(tmp_path, "barren_plateau", bp, interval_s=0.0):
        got = barren_plateau.execute(bp)
    (line,) = warnings(capsys.readouterr().err)
    assert "No space left on device" in line
    assert np.isfinite(got["grad_norm"]).all()


def test_a_sweep_waiting_on_a_lock_says_who_holds_it(tmp_path, capsys):
    import socket
    import threading

    store = Store(tmp_path)
    with store.lock(toykind.NAME, "k"):
        t = threading.Thread(target=lambda: store.lock(toykind.NAME, "k").__enter__())
        t.start()
        t.join(0.5)
        assert t.is_alive()  # waits
    t.join(5)
    (line,) = warnings(capsys.readouterr().err)
    assert f"pid {os.getpid()}" in line and socket.gethostname() in line and "since" in line


def test_a_read_only_store_with_a_damaged_entry_still_serves_the_healthy_ones(tmp_path, capsys, monkeypatch):
    import yaml

    from study.pipeline.executors import Execution, run_sweep
    from study.pipeline.sweep import load_sweep

    sweep_file = tmp_path / "toy_sweep.yaml"
    sweep_file.write_text(yaml.safe_dump({"kind": toykind.NAME, "groups": {"g": {"vary": {"seed": [0, 1]}}},
                                          "profiles": {"paper": {}}}))
    sweep = load_sweep(sweep_file, "paper")
    root = tmp_path / "results"
    healthy, damaged = (run_sweep([s], root, Execution(workers=0, progress=False))[0] for s in sweep.runs)
    _truncate(damaged.path / "metrics.npz")
    store_mod._VERIFIED.clear()

    def read_only(*a, **k):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(store_mod.os, "rename", read_only)
    monkeypatch.setattr(checkpoint.os, "rename", read_only)
    capsys.readouterr()
    assert main(["ls", str(sweep_file), "--results", str(root)]) == 0
    cap = capsys.readouterr()
    assert "1 of 2 stored, 1 missing" in cap.out and "cannot be moved aside" in cap.err
    (r,) = run_sweep(sweep.runs[:1], root, Execution(workers=0, progress=False))
    assert r.cached and r.key == healthy.key
    assert hashlib.sha256((damaged.path / "metrics.npz").read_bytes()).hexdigest()  # left in place
