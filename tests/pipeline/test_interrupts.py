"""Interrupts that lose little and say so: the first checkpoint of a run comes within a minute, and Ctrl-C
names how many runs are stored and which runs a rerun resumes from their checkpoint (and how old it is)."""
from __future__ import annotations

import os
from pathlib import Path

from study.base.fileio import write_json
from study.pipeline import scheduling
from study.pipeline.executors import interrupted_note
from study.pipeline.sweep import load_sweep
from study.records import checkpoint
from study.records.kinds import kind as run_kind
from study.records.store import Store

ROOT = Path(__file__).resolve().parents[2]


def test_the_first_checkpoint_comes_within_a_minute_then_every_interval(tmp_path, monkeypatch):
    monkeypatch.delenv(checkpoint.INTERVAL_ENV, raising=False)
    ck = checkpoint.Checkpoint(tmp_path / "c.pt")
    assert ck.interval_s == checkpoint.DEFAULT_INTERVAL_S and ck._due() == checkpoint.FIRST_S <= 60
    ck.saves = 1
    assert ck._due() == checkpoint.DEFAULT_INTERVAL_S
    named = checkpoint.Checkpoint(tmp_path / "c.pt", interval_s=1e9)
    assert named._due() == 1e9, "an interval the caller names holds from the start"
    monkeypatch.setenv(checkpoint.INTERVAL_ENV, "5")
    assert checkpoint.Checkpoint(tmp_path / "c.pt")._due() == 5.0


def _checkpoint(store: Store, kind: str, config, age: float, now: float) -> Path:
    path = checkpoint.path_for(store.root, kind, config)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"state")
    os.utime(path, (now - age, now - age))
    return path


def test_an_interrupted_sweep_says_what_is_stored_and_what_resumes_from_where(tmp_path, monkeypatch):
    sweep = load_sweep(ROOT / "params" / "target_period.yaml", "smoke")
    specs = list(sweep.runs)[:4]
    store = Store(tmp_path)
    stored = {store.key(specs[0].kind, specs[0].config)}
    monkeypatch.setattr(Store, "contains", lambda self, kind, config: self.key(kind, config) in stored)
    now = 1_000_000.0
    _checkpoint(store, specs[1].kind, specs[1].config, 40, now)  # a run alone, saved 40 s ago
    pack_kind = run_kind(specs[2].kind).pack_kind  # a pack of the last two runs: its record names its members
    pack = run_kind(pack_kind).pack([s.config for s in specs[2:]])
    _checkpoint(store, pack_kind, pack, 25, now)
    key = store.key(pack_kind, pack)
    write_json(store.root / checkpoint.PARTIAL_DIR / scheduling.PACKS_DIR / f"{key}.json",
               [store.key(s.kind, s.config) for s in specs[2:]])
    note = interrupted_note(specs, store, now=now)
    assert note.startswith("1 of 4 runs stored; a rerun resumes ")
    assert f"{specs[1].label} from their checkpoint of 40 s ago" in note
    assert f"{specs[2].label}, {specs[3].label} from their checkpoint of 25 s ago" in note
    assert "from the beginning" not in note
    stored.clear()
    bare = interrupted_note(specs, Store(tmp_path / "empty"), now=now)
    assert bare == "0 of 4 runs stored; a rerun starts the other 4 from the beginning"
