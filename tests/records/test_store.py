"""Results store: hashing, round trip, atomic writes, temp dirs of killed writers."""
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import toykind  # the tests folder is on sys.path (conftest.py)
from toykind import ToyConfig, ToyEnv, ToyModel

from study.base.config import to_dict
from study.records.identity import config_hash
from study.records.store import Store, StoreError

KIND = toykind.NAME


def _metrics(seed=0):
    rng = np.random.default_rng(seed)
    return {"loss": rng.normal(size=(2, 5)), "solved": np.array([3, -1]), "flag": np.array(True)}


def _variants(cfg):
    """One config per leaf value of cfg, each differing from cfg in exactly that value."""
    out = {}

    def bump(v, tp_hint):
        if isinstance(v, bool):
            return not v
        if isinstance(v, int):
            return v + 1
        if isinstance(v, float):
            return v + 0.5
        if isinstance(v, tuple):
            return v[:-1] + (v[-1] + "'",)
        return tp_hint[v]

    literals = {"cpu": "cuda", "Line-v0": "Plane-v0", "sgd": "momentum"}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            for name, sub in _variants(v).items():
                out[f"{f.name}.{name}"] = dataclasses.replace(cfg, **{f.name: sub})
        elif f.name == "width":  # width and features must change together
            out[f.name] = dataclasses.replace(cfg, width=v + 1, features=cfg.features + ("extra",))
        else:
            out[f.name] = dataclasses.replace(cfg, **{f.name: bump(v, literals)})
    return out


def test_hash_changes_with_every_config_value():
    base = ToyConfig()
    h0 = config_hash(KIND, base)
    variants = _variants(base)
    names = {"agents", "seed", "sleep", "env.id", "env.steps", "model.lr", "model.width", "model.features"}
    assert names <= set(variants)
    hashes = {name: config_hash(KIND, c) for name, c in variants.items()}
    assert all(h != h0 for h in hashes.values()), hashes
    assert len(set(hashes.values())) == len(hashes)
    assert len(h0) == 16 and int(h0, 16) >= 0
    assert config_hash("other_kind", base) != h0


def test_hash_is_of_the_resolved_config():
    # a dict, defaults spelled out or not, and an int for a float field are the same run
    assert config_hash(KIND, {}) == config_hash(KIND, ToyConfig())
    assert config_hash(KIND, {"model": {"lr": 1}}) == config_hash(KIND, ToyConfig(model=ToyModel(lr=1.0)))
    assert config_hash(KIND, ToyConfig(model=ToyModel(lr=1))) == config_hash(KIND, {"model": {"lr": 1.0}})


def test_put_then_get_round_trip(tmp_path):
    store = Store(tmp_path / "results")
    cfg = ToyConfig(seed=11, env=ToyEnv(steps=5))
    assert store.get(KIND, cfg) is None
    m = _metrics()
    store.put(KIND, cfg, m, {"wall_seconds": 1.5, "started": "t0", "ended": "t1"})
    r = store.get(KIND, cfg)
    assert r is not None and r.cached and r.config == cfg
    assert r.path == tmp_path / "results" / KIND / config_hash(KIND, cfg)
    assert {"config.json", "meta.json", "metrics.npz"} <= {p.name for p in r.path.iterdir()}
    stored = json.loads((r.path / "config.json").read_text())
    assert stored == {"kind": KIND, "config": to_dict(cfg)}
    assert r.meta["seed"] == 11 and r.meta["wall_seconds"] == 1.5 and r.meta["started"] == "t0"
    assert {"python", "numpy", "study"} <= set(r.meta["versions"]) and r.meta["host"]
    assert set(r.metrics) == set(m)
    for k in m:
        np.testing.assert_array_equal(r[k], m[k])
        assert r[k].dtype == np.asarray(m[k]).dtype
    assert [x.key for x in store.results(KIND)] == [r.key]


def test_partial_temp_dir_is_not_a_result_and_rerun_completes(tmp_path):
    store = Store(tmp_path)
    cfg = ToyConfig(seed=3)
    key = config_hash(KIND, cfg)
    tmp = tmp_path / KIND / f".tmp-{key}-4242-deadbeef"
    tmp.mkdir(parents=True)
    (tmp / "config.json").write_text(json.dumps({"kind": KIND, "config": to_dict(cfg)}))
    (tmp / "metrics.npz").write_bytes(b"PK\x03\x04 truncated")
    assert store.get(KIND, cfg) is None
    assert list(store.results()) == []
    assert store.temp_dirs() == [tmp]
    assert store.clean_temp(min_age_s=3600) == []  # too fresh to be called stale
    store.put(KIND, cfg, _metrics(1))
    r = store.get(KIND, cfg)
    np.testing.assert_array_equal(r["loss"], _metrics(1)["loss"])
    assert store.clean_temp(min_age_s=0) == [tmp]
    assert store.temp_dirs() == [] and store.get(KIND, cfg) is not None


_KILLED_WRITER = r"""
import os, sys
sys.path.insert(0, sys.argv[2])
import numpy as np, toykind
from study.records import store as st

def savez(f, **arrays):
    f.write(b"PK\x03\x04 half an archive")
    f.flush()
    os._exit(9)  # killed while writing metrics.npz

st.np.savez = savez
st.Store(sys.argv[1]).put("toy", toykind.ToyConfig(seed=5), {"loss": np.ones(3)})
"""


def test_writer_killed_mid_write_leaves_only_a_temp_dir(tmp_path):
    tests_dir = str(Path(__file__).resolve().parents[1])
    proc = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(tmp_path), tests_dir],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 9, proc.stderr
    store = Store(tmp_path)
    cfg = ToyConfig(seed=5)
    (tmp,) = store.temp_dirs(KIND)
    assert tmp.name.startswith(f".tmp-{config_hash(KIND, cfg)}-")
    assert not (tmp_path / KIND / config_hash(KIND, cfg)).exists()
    assert store.get(KIND, cfg) is None
    r = store.put(KIND, cfg, {"loss": np.arange(3.0)})
    np.testing.assert_array_equal(store.get(KIND, cfg)["loss"], np.arange(3.0))
    assert r.key == config_hash(KIND, cfg)


def test_failed_write_removes_its_temp_dir(tmp_path, monkeypatch):
    from study.records import store as st

    def broken(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(st.np, "savez", broken)
    store = Store(tmp_path)
    with pytest.raises(OSError, match="disk full"):
        store.put(KIND, ToyConfig(), _metrics())
    assert store.temp_dirs() == [] and store.get(KIND, ToyConfig()) is None


def test_second_writer_keeps_the_first_result(tmp_path):
    store = Store(tmp_path)
    store.put(KIND, ToyConfig(), _metrics(0))
    r = store.put(KIND, ToyConfig(), _metrics(1))
    np.testing.assert_array_equal(r["loss"], _metrics(0)["loss"])
    assert store.temp_dirs() == []


def _truncate(p):
    data = (p / "metrics.npz").read_bytes()
    (p / "metrics.npz").write_bytes(data[: len(data) // 2])


def _edit_config(p):
    data = json.loads((p / "config.json").read_text())
    data["config"]["agents"] = 99
    (p / "config.json").write_text(json.dumps(data))


def _other_npz(p):
    with open(p / "metrics.npz", "wb") as f:
        np.savez(f, loss=np.zeros(3))


def _clear(p):
    for c in p.iterdir():
        c.unlink()


DAMAGE = {
    "truncated npz": (_truncate, "bytes"),
    "empty npz": (lambda p: (p / "metrics.npz").write_bytes(b""), "bytes"),
    "other npz": (_other_npz, "metrics.npz"),
    "missing meta.json": (lambda p: (p / "meta.json").unlink(), "missing meta.json"),
    "garbage config.json": (lambda p: (p / "config.json").write_text("{not json"), "not valid JSON"),
    "binary config.json": (lambda p: (p / "config.json").write_bytes(b"\xff\xfe\x00"), "config.json"),
    "edited config.json": (_edit_config, "does not hash"),
    "garbage meta.json": (lambda p: (p / "meta.json").write_text("[1, 2"), "meta.json is not valid JSON"),
    "empty folder": (_clear, "empty folder"),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_damaged_entry_is_moved_aside_with_one_warning_and_recomputed(tmp_path, capsys, damage):
    store = Store(tmp_path)
    r = store.put(KIND, ToyConfig(), _metrics())
    fn, why = DAMAGE[damage]
    fn(r.path)
    capsys.readouterr()
    assert store.get(KIND, ToyConfig()) is None  # never served
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and why in err[0] and ".quarantine" in err[0], err
    (moved,) = (tmp_path / ".quarantine").iterdir()
    assert moved.name.startswith(f"{KIND}-{r.key}-") and not r.path.exists()
    assert list(store.results()) == [] and not store.contains(KIND, ToyConfig())
    again = store.put(KIND, ToyConfig(), _metrics(2))  # recomputed into place
    np.testing.assert_array_equal(store.get(KIND, ToyConfig())["loss"], _metrics(2)["loss"])
    assert again.key == r.key


def test_unreadable_digest_is_removed_with_one_warning_and_the_run_still_served(tmp_path, capsys):
    from study.records import digest
    from study.records import store as store_mod

    store = Store(tmp_path)
    r = store.put(KIND, ToyConfig(), _metrics())
    (r.path / digest.DIGEST_FILE).write_bytes(b"PK\x03\x04 truncated")
    store_mod._VERIFIED.clear()  # as a new process would read it
    capsys.readouterr()
    got = store.get(KIND, ToyConfig())
    err = capsys.readouterr().err.strip().splitlines()
    assert got is not None and len(err) == 1 and "digest.npz: cannot be read" in err[0], err
    assert not (r.path / digest.DIGEST_FILE).exists()
    assert digest.of_result(got)["step_stride"] is not None  # made again from metrics.npz


def test_meta_records_checksum_and_array_names(tmp_path):
    r = Store(tmp_path).put(KIND, ToyConfig(), _metrics())
    rec = r.meta["metrics_file"]
    assert rec["arrays"] == ["flag", "loss", "solved"]
    assert rec["bytes"] == (r.path / "metrics.npz").stat().st_size
    import hashlib

    assert rec["sha256"] == hashlib.sha256((r.path / "metrics.npz").read_bytes()).hexdigest()


def test_entry_without_checksum_is_verified_by_loading_and_upgraded(tmp_path, capsys):
    store = Store(tmp_path)
    r = store.put(KIND, ToyConfig(), _metrics())
    meta = json.loads((r.path / "meta.json").read_text())
    del meta["metrics_file"]
    (r.path / "meta.json").write_text(json.dumps(meta))
    got = store.get(KIND, ToyConfig())
    assert got is not None and capsys.readouterr().err == ""
    assert "metrics_file" in json.loads((r.path / "meta.json").read_text())
    (r.path / "meta.json").write_text(json.dumps(meta))
    _truncate(r.path)
    assert store.get(KIND, ToyConfig()) is None and "cannot be read" in capsys.readouterr().err


def test_metrics_damaged_after_the_read_give_one_line_store_error(tmp_path):
    store = Store(tmp_path)
    store.put(KIND, ToyConfig(), _metrics())
    r = store.get(KIND, ToyConfig())
    (r.path / "metrics.npz").write_bytes(b"")
    with pytest.raises(StoreError, match="cannot be read.*store check --repair") as e:
        _ = r.metrics
    assert "\n" not in str(e.value)


def test_store_check_reports_repairs_and_removes_stale_temps(tmp_path):
    store = Store(tmp_path)
    good = store.put(KIND, ToyConfig(seed=1), _metrics())
    bad = store.put(KIND, ToyConfig(seed=2), _metrics())
    _truncate(bad.path)
    stale = tmp_path / KIND / ".tmp-abc-1-2"
    stale.mkdir()
    os.utime(stale, (0, 0))
    fresh = tmp_path / KIND / ".tmp-def-1-2"
    fresh.mkdir()
    report = store.check()
    assert report.intact == 1 and [p for p, _ in report.damaged] == [bad.path] and bad.path.exists()
    assert report.temp_removed == [stale] and fresh.exists() and not stale.exists()
    assert "--repair" in report.lines()[-1]
    report = store.check(repair=True)
    assert report.quarantined == [bad.path] and not bad.path.exists()
    assert store.check().damaged == [] and store.get(KIND, ToyConfig(seed=1)).key == good.key


def test_put_over_a_damaged_entry_replaces_it(tmp_path):
    store = Store(tmp_path)
    r = store.put(KIND, ToyConfig(), _metrics(0))
    _truncate(r.path)
    r2 = store.put(KIND, ToyConfig(), _metrics(1))
    np.testing.assert_array_equal(r2["loss"], _metrics(1)["loss"])


def test_read_only_store_with_a_damaged_entry_serves_it_as_missing(tmp_path, capsys):
    store = Store(tmp_path)
    r = store.put(KIND, ToyConfig(), _metrics())
    _truncate(r.path)
    os.chmod(tmp_path, 0o555)
    os.chmod(tmp_path / KIND, 0o555)
    try:
        if os.access(tmp_path / KIND, os.W_OK):
            pytest.skip("running as a user who can write anywhere")
        assert store.get(KIND, ToyConfig()) is None
        assert "cannot be moved aside" in capsys.readouterr().err and r.path.exists()
    finally:
        os.chmod(tmp_path / KIND, 0o755)
        os.chmod(tmp_path, 0o755)


def test_non_numeric_metric_is_rejected(tmp_path):
    with pytest.raises(StoreError, match="bad"):
        Store(tmp_path).put(KIND, ToyConfig(), {"bad": np.array([{"a": 1}], dtype=object)})
    assert not (tmp_path / KIND / config_hash(KIND, ToyConfig())).exists()


def test_results_lists_complete_runs_with_typed_configs(tmp_path):
    store = Store(tmp_path)
    for s in range(3):
        store.put(KIND, ToyConfig(seed=s), _metrics(s))
    (tmp_path / KIND / ".tmp-x-1-2").mkdir()
    (tmp_path / ".quarantine" / "toy-x").mkdir(parents=True)
    with store.lock(KIND, "x"):
        pass
    found = sorted(r.config.seed for r in store.results())
    assert found == [0, 1, 2]
    assert os.path.isdir(tmp_path / KIND / ".tmp-x-1-2")


def test_lock_is_per_key_and_a_filesystem_without_locks_goes_on_unlocked(tmp_path, monkeypatch):
    import errno
    import threading

    from study.records import store as st

    store = Store(tmp_path)
    order = []

    def second():
        with store.lock(KIND, "a"):
            order.append("second")

    with store.lock(KIND, "a"):
        t = threading.Thread(target=second)
        t.start()
        t.join(0.3)
        with store.lock(KIND, "b"):  # another key is free
            order.append("other key")
        order.append("first done")
    t.join(5)
    assert order == ["other key", "first done", "second"]

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(st.fcntl, "flock", no_locks)
    with store.lock(KIND, "c"):
        pass
