"""Issue 36: nothing in a store or a digest folder is trusted for its name alone, and nothing in it runs.

One test per failure the issue lists (another run's checkpoint, code in a checkpoint, another run's entry, another
run's digest, a lock that is a symbolic link, an edited reference), then a crafted pickle planted everywhere the
package reads, and the bad entries that must not stop a store (docs/store.md#what-the-store-guarantees)."""
from __future__ import annotations

import json
import os
import pickle
import shutil

import numpy as np
import pytest
import toykind  # the tests folder is on sys.path (conftest.py)
from test_reliability_partial import dqn_cfg, killed_checkpoint, warnings

from study import verify
from study.base.config import to_dict
from study.cli import main
from study.pipeline import scheduling
from study.pipeline.specs import RunSpec
from study.records import checkpoint, digest
from study.records import store as store_mod
from study.records.digest import store_run
from study.records.preflight import PreflightError
from study.records.store import Store, StoreError
from study.trainers.dqn import train

REFERENCE = os.path.join(os.path.dirname(__file__), "..", "..", "reports", "paper")
REF_KEY = "aadf06a6f00c31ae"  # target_period's sample run (study.verify.SAMPLE)


def _toy(store: Store, seed: int, digest_too: bool = False):
    metrics = {"loss": np.full((2, 3), float(seed)), "weights": np.zeros((2, 3))}
    put = store_run if digest_too else Store.put
    return put(store, toykind.NAME, toykind.ToyConfig(seed=seed), metrics)


def _check(root, capsys, repair: bool = False) -> str:
    capsys.readouterr()
    main(["store", "check", *(["--repair"] if repair else []), "--results", str(root)])
    return capsys.readouterr().out


# --------------------------------------------------------------------------- the six failures


def test_another_runs_checkpoint_is_never_resumed(tmp_path, capsys):
    """Failure 1: run A's checkpoint copied into run B's .partial/ folder (same agents and shapes)."""
    a, b = dqn_cfg(dqn={"episodes": 2, "target_every": 3}), dqn_cfg(dqn={"episodes": 2, "target_every": 7})
    mine = checkpoint.path_for(tmp_path, "dqn", b)
    killed_checkpoint(checkpoint.path_for(tmp_path, "dqn", a), a)
    mine.parent.mkdir(parents=True)
    shutil.copy(checkpoint.path_for(tmp_path, "dqn", a), mine)
    out = _check(tmp_path, capsys)  # store check names the file and the run it is of
    assert f"{mine}: cannot be resumed" in out and f"dqn-{Store().key('dqn', a)}" in out
    got, resumed = checkpoint.checkpointed(tmp_path, "dqn", b, lambda c, p: train(c))
    (line,) = warnings(capsys.readouterr().err)
    assert str(mine) in line and ".quarantine" in line and not resumed
    for key in ("returns", "loss"):
        np.testing.assert_array_equal(got[key], train(b)[key], err_msg=key)


def test_a_partial_folder_that_is_a_symbolic_link_is_refused_and_removed_as_a_link(tmp_path, capsys):
    """Failure 1, second case: .partial/<run> a symbolic link to another run's folder."""
    a, b = dqn_cfg(dqn={"episodes": 2, "target_every": 3}), dqn_cfg(dqn={"episodes": 2, "target_every": 7})
    elsewhere = tmp_path / "elsewhere" / "checkpoint.pt"
    killed_checkpoint(elsewhere, a)
    mine = checkpoint.path_for(tmp_path / "results", "dqn", b)
    mine.parent.parent.mkdir(parents=True)
    mine.parent.symlink_to(elsewhere.parent)
    assert "a symbolic link" in _check(tmp_path / "results", capsys)
    _, resumed = checkpoint.checkpointed(tmp_path / "results", "dqn", b, lambda c, p: train(c))
    (line,) = warnings(capsys.readouterr().err)
    assert str(mine.parent) in line and "symbolic link" in line and not resumed
    assert elsewhere.is_file() and not os.path.lexists(mine.parent)  # the link moved aside, its target intact
    ck = checkpoint.Checkpoint(mine)
    mine.parent.symlink_to(elsewhere.parent)
    ck.remove()
    assert elsewhere.is_file() and not os.path.lexists(mine.parent)


class Planted:
    """A pickle whose loading would create a marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_code_in_a_checkpoint_never_runs(tmp_path, capsys):
    """Failure 2: a crafted pickle as a run's checkpoint.pt, plain and in torch's zip format."""
    import torch

    marker = tmp_path / "ran"
    bp = dqn_cfg()
    ck = checkpoint.path_for(tmp_path, "dqn", bp)
    for write in (lambda p: p.write_bytes(pickle.dumps(Planted(marker))), lambda p: torch.save(Planted(marker), p)):
        ck.parent.mkdir(parents=True, exist_ok=True)
        write(ck)
        (ck.parent / "config.json").write_text(json.dumps({"kind": "dqn", "config": to_dict(bp)}))
        assert str(ck) in _check(tmp_path, capsys)
        _, resumed = checkpoint.checkpointed(tmp_path, "dqn", bp, lambda c, p: train(c))
        assert not resumed and not marker.exists()


def test_an_entry_holding_another_runs_files_is_never_served(tmp_path, capsys):
    """Failure 3: metrics.npz, meta.json and digest.npz of entry A copied into entry B."""
    store = Store(tmp_path)
    a, b = _toy(store, 1, digest_too=True), _toy(store, 2, digest_too=True)
    for name in ("metrics.npz", "meta.json", "digest.npz"):
        shutil.copy(a.path / name, b.path / name)
    store_mod._VERIFIED.clear()
    out = _check(tmp_path, capsys)
    assert f"{b.path}: meta.json names the run {toykind.NAME!r}/{a.key!r}" in out and "1 intact, 1 damaged" in out
    assert store.get(toykind.NAME, toykind.ToyConfig(seed=2)) is None
    (line,) = warnings(capsys.readouterr().err)
    assert str(b.path) in line and ".quarantine" in line
    assert [r.key for r in store.results()] == [a.key]


@pytest.mark.parametrize("recorded", [True, False], ids=["recorded", "stored before the record"])
def test_another_runs_digest_in_an_entry_is_never_exported(tmp_path, capsys, recorded):
    """Failure 4: entry B's digest.npz replaced by entry A's."""
    store = Store(tmp_path)
    a, b = _toy(store, 1, digest_too=True), _toy(store, 2, digest_too=True)
    if not recorded:
        meta = json.loads((b.path / "meta.json").read_text())
        assert "digest.npz" in meta.pop("derived")
        (b.path / "meta.json").write_text(json.dumps(meta))
    shutil.copy(a.path / "digest.npz", b.path / "digest.npz")
    store_mod._VERIFIED.clear()
    out = _check(tmp_path, capsys)
    assert f"{b.path / 'digest.npz'}: is not" in out and "1 intact, 1 damaged" in out
    _check(tmp_path, capsys, repair=True)
    assert "2 intact, 0 damaged" in _check(tmp_path, capsys)
    assert digest.load(b.path / "digest.npz")["loss"][0, 0] == 2.0  # made again from B's metrics.npz
    shutil.copy(a.path / "digest.npz", b.path / "digest.npz")
    store_mod._VERIFIED.clear()
    served = digest.of_result(store.get(toykind.NAME, toykind.ToyConfig(seed=2)))  # what report --export writes
    assert served["loss"][0, 0] == 2.0
    assert str(b.path / "digest.npz") in capsys.readouterr().err


def test_a_lock_that_is_a_symbolic_link_is_refused_and_its_target_kept(tmp_path, capsys):
    """Failure 5: results/.locks/<kind>-<key>.lock linked to a file outside the store."""
    outside = tmp_path / "outside.txt"
    outside.write_text("precious")
    store = Store(tmp_path / "results")
    lock = store.root / ".locks" / f"{toykind.NAME}-0123456789abcdef.lock"
    lock.parent.mkdir(parents=True)
    lock.symlink_to(outside)
    with pytest.raises(StoreError, match="a symbolic link, never followed"):
        with store.lock(toykind.NAME, "0123456789abcdef"):
            pass
    assert outside.read_text() == "precious"
    assert f"{lock}: a symbolic link" in _check(store.root, capsys)
    _check(store.root, capsys, repair=True)
    assert not os.path.lexists(lock) and outside.read_text() == "precious"


@pytest.fixture
def signed(tmp_path):
    """A signed copy of one reference digest, its index and its notebook's claims.json."""
    folder = tmp_path / "paper" / "digests"
    folder.mkdir(parents=True)
    index = json.loads(open(os.path.join(REFERENCE, "digests", "index.json")).read())
    index["runs"] = {REF_KEY: index["runs"][REF_KEY]}
    (folder / "index.json").write_text(json.dumps(index))
    for suffix in (".npz", ".json"):
        shutil.copy(os.path.join(REFERENCE, "digests", REF_KEY + suffix), folder)
    claims = tmp_path / "paper" / "figures" / "target_period" / "claims.json"
    claims.parent.mkdir(parents=True)
    shutil.copy(os.path.join(REFERENCE, "figures", "target_period", "claims.json"), claims)
    digest.write_manifest(folder)
    digest.check_signed(folder)
    return folder


def test_an_edited_reference_digest_is_named_before_anything_is_drawn_or_retrained(signed, monkeypatch):
    """Failure 6: episodes 150+ set to 10 (and the size in index.json kept right): verify, report, claims stop."""
    path = signed / f"{REF_KEY}.npz"
    arrays = digest.load(path)
    arrays["returns"][:, 150:] = 10.0
    digest.save(path, arrays)
    index = json.loads((signed / "index.json").read_text())
    index["runs"][REF_KEY]["bytes"] = path.stat().st_size
    (signed / "index.json").write_text(json.dumps(index))
    monkeypatch.setattr(verify, "RETRAIN", {})  # nothing may be retrained
    lines = []
    assert not verify.verify(signed, (("run", REF_KEY),), echo=lines.append)
    (line,) = lines
    assert str(path) in line and "changed since the reference was signed" in line
    from study import report

    monkeypatch.setattr(report, "reproduce", lambda *a, **k: pytest.fail("drawn from an edited reference"))
    with pytest.raises(digest.DigestError, match=str(path)):
        report.report("paper", reports=signed.parent.parent)


def test_an_edited_or_garbled_claims_json_is_named(signed):
    claims = signed.parent / "figures" / "target_period" / "claims.json"
    for text in ('[{"claim": "edited by hand"}]', "{garbled"):
        claims.write_text(text)
        with pytest.raises(digest.DigestError, match=f"{claims}: changed"):
            digest.check_signed(signed)
    digest.write_manifest(signed)  # signing what is there now, once trusted
    digest.check_signed(signed)


def test_an_unsigned_reference_is_refused_naming_the_command_that_signs_it(signed):
    (signed / "manifest.json").unlink()
    with pytest.raises(digest.DigestError, match="python -m study sign"):
        digest.check_signed(signed)
    assert main(["sign", str(signed)]) == 0
    digest.check_signed(signed)


def test_a_digest_of_another_kind_is_refused_by_name(signed):
    sidecar = signed / f"{REF_KEY}.json"
    info = json.loads(sidecar.read_text())
    spec = RunSpec("dqn", "g", {}, info["config"])
    assert digest.Digests(signed).get(spec) is not None
    info["kind"] = "barren_plateau"
    sidecar.write_text(json.dumps(info))
    with pytest.raises(digest.DigestError, match=f"{sidecar}: a digest of kind 'barren_plateau'"):
        digest.Digests(signed).get(spec)


# --------------------------------------------------------------------------- no code from data


def test_a_crafted_pickle_planted_anywhere_the_package_reads_never_runs(tmp_path, capsys):
    """Every file of an entry, of .partial/ and of a digest folder replaced by a pickle that would create a file."""
    import torch

    marker = tmp_path / "ran"
    bad = pickle.dumps(Planted(marker))
    store = Store(tmp_path / "results")
    entries = [_toy(store, seed, digest_too=True) for seed in range(4)]
    for entry, name in zip(entries, ("metrics.npz", "meta.json", "config.json", "digest.npz"), strict=True):
        (entry.path / name).write_bytes(bad)
    c = dqn_cfg()
    run_dir = checkpoint.path_for(store.root, "dqn", c).parent
    run_dir.mkdir(parents=True)
    for name in ("checkpoint.pt", "config.json", "shards.json"):
        (run_dir / name).write_bytes(bad)
    items = run_dir.with_name("barren_plateau-0123456789abcdef")
    items.mkdir()
    torch.save(Planted(marker), items / "checkpoint.pt")
    packs = store.root / ".partial" / "packs"
    packs.mkdir()
    (packs / "0123456789abcdef.json").write_bytes(bad)
    _check(store.root, capsys)
    _check(store.root, capsys, repair=True)
    assert [r.key for r in store.results()] == [entries[3].key]  # its digest made again from metrics.npz
    checkpoint.checkpointed(store.root, "dqn", c, lambda config, p: train(config))
    scheduling.plan([RunSpec("dqn", "g", {}, c)], store, workers=2)
    folder, key = tmp_path / "digests", digest.match_key("dqn", c)
    folder.mkdir()
    (folder / "index.json").write_text("{}")
    for suffix in (".npz", ".json"):
        (folder / f"{key}{suffix}").write_bytes(bad)
    with pytest.raises(digest.DigestError):
        digest.Digests(folder).get(RunSpec("dqn", "g", {}, c))
    with pytest.raises(digest.DigestError):
        digest.load(folder / f"{key}.npz")
    with pytest.raises(digest.DigestError):
        digest.write_manifest(folder)
    assert not verify.check(folder, "run", key).ok
    assert not marker.exists()


# --------------------------------------------------------------------------- one bad entry never stops the store


@pytest.mark.parametrize("meta", [
    lambda m: {**m, "metrics_file": {**m["metrics_file"], "arrays": 5}},
    lambda m: {**m, "metrics_file": 5},
    lambda m: {**m, "derived": [1, 2]},
    lambda m: [m],
    lambda m: "[" * 100_000 + "]" * 100_000,
], ids=["arrays: 5", "metrics_file: 5", "derived a list", "a list", "nested deeply"])
def test_a_meta_json_of_the_wrong_shape_is_quarantined_by_name_and_the_others_served(tmp_path, capsys, meta):
    store = Store(tmp_path)
    good, bad = _toy(store, 1), _toy(store, 2)
    edited = meta(json.loads((bad.path / "meta.json").read_text()))
    (bad.path / "meta.json").write_text(edited if isinstance(edited, str) else json.dumps(edited))
    store_mod._VERIFIED.clear()
    out = _check(tmp_path, capsys)
    assert f"{bad.path}: meta.json" in out and "1 intact, 1 damaged" in out
    assert main(["ls", "--results", str(tmp_path)]) == 0
    capsys.readouterr()
    assert [r.key for r in store.results()] == [good.key]
    (line,) = warnings(capsys.readouterr().err)
    assert str(bad.path) in line and "meta.json" in line


def test_a_folder_that_should_be_a_directory_is_caught_before_any_compute(tmp_path):
    from study.records.preflight import check_folders

    (tmp_path / toykind.NAME).write_text("a file where the runs go")
    with pytest.raises(PreflightError, match=f"{tmp_path / toykind.NAME}: not a folder"):
        check_folders(tmp_path, [toykind.NAME])
    (tmp_path / toykind.NAME).unlink()
    (tmp_path / ".quarantine").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(PreflightError, match="a symbolic link"):
        check_folders(tmp_path, [toykind.NAME])


# --------------------------------------------------------------------------- leftovers


def test_orphaned_partial_files_are_named_and_removed_by_repair(tmp_path, capsys):
    """A checkpoint folder of a stored run, a pack record whose members are all stored, a pack's folder that no
    record plans: named by store check, removed by --repair."""
    store = Store(tmp_path)
    done = _toy(store, 1)
    partial = tmp_path / ".partial"
    finished = partial / f"{toykind.NAME}-{done.key}"
    finished.mkdir(parents=True)
    (finished / "config.json").write_text(json.dumps({"kind": toykind.NAME, "config": to_dict(done.config)}))
    record = partial / "packs" / "0123456789abcdef.json"
    record.parent.mkdir()
    record.write_text(json.dumps([done.key]))
    unplanned = partial / "dqn_pack-fedcba9876543210"
    unplanned.mkdir()
    out = _check(tmp_path, capsys)
    for path in (finished, record, unplanned):
        assert f"{path}: orphaned" in out, out
    assert "3 left over" in out
    _check(tmp_path, capsys, repair=True)
    assert not any(os.path.lexists(p) for p in (finished, record, unplanned))
    assert "left over" not in _check(tmp_path, capsys)


# --------------------------------------------------------------------------- smaller items


@pytest.mark.parametrize("value", ["offf", "0"])
def test_a_misspelt_study_schedule_is_one_line(monkeypatch, value):
    from study.base.config import ConfigError

    monkeypatch.setenv("STUDY_SCHEDULE", value)
    with pytest.raises(ConfigError, match=f"STUDY_SCHEDULE={value!r}: expected on or off"):
        scheduling.scheduling_on()
    for ok, on in (("off", False), ("OFF", False), ("on", True), ("", True)):
        monkeypatch.setenv("STUDY_SCHEDULE", ok)
        assert scheduling.scheduling_on() is on


def test_an_empty_results_folder_is_refused(capsys):
    assert main(["store", "check", "--results", ""]) == 2
    assert "--results '': names no folder" in capsys.readouterr().err


def test_a_run_another_process_computed_meanwhile_is_counted_as_such(tmp_path, monkeypatch, capsys):
    """The closing line counts what this sweep computed, not what it waited for and loaded."""
    from study.pipeline import executors
    from study.pipeline.executors import Execution, run_sweep

    specs = [RunSpec(toykind.NAME, "g", {"seed": s}, toykind.ToyConfig(seed=s)) for s in (1, 2)]
    store = Store(tmp_path)
    real = executors._compute

    def other_process_first(todo, *args, **kw):  # another sweep stores the first run while this one plans
        _toy(store, 1)
        return real(todo, *args, **kw)

    monkeypatch.setattr(executors, "_compute", other_process_first)
    out = run_sweep(specs, store, Execution(workers=0, progress=True))
    assert (out.cached, out.computed, out.waited) == (0, 1, 1)
    assert "0 cached, 1 computed, 1 computed by another process meanwhile" in capsys.readouterr().out


@pytest.mark.parametrize("text", ["a." * 5000 + "b=1", "seed=" + "9" * 120 * 1024], ids=["deep key", "huge value"])
def test_a_deep_or_huge_set_is_one_short_line(text):
    from study.pipeline.overrides import parse_assignments
    from study.pipeline.sweep_file import SweepError

    with pytest.raises(SweepError) as e:
        parse_assignments(text)
    assert "\n" not in str(e.value) and len(str(e.value)) < 300 and "levels deep" in str(e.value)


def test_a_pack_record_of_other_members_is_named_by_store_check(tmp_path, capsys, monkeypatch):
    from test_reliability_partial import packable

    monkeypatch.setattr(scheduling, "estimate", lambda s: 1.0)
    store = Store(tmp_path)
    (task, members), = scheduling.plan(packable(), store, workers=0).packs
    folder = checkpoint.path_for(tmp_path, task.kind, task.config).parent
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"kind": task.kind, "config": to_dict(task.config)}))
    record = tmp_path / ".partial" / "packs" / f"{folder.name.rpartition('-')[2]}.json"
    assert "0 damaged" in _check(tmp_path, capsys)
    record.write_text(json.dumps([store.key("dqn", dqn_cfg(seed=9))] * 2))
    out = _check(tmp_path, capsys)
    assert f"{record}: ValueError: its members are not those of the pack" in out and "1 damaged" in out


def test_a_record_that_does_not_fit_on_the_disk_warns_and_the_sweep_goes_on(tmp_path, capsys, monkeypatch):
    import errno

    from test_reliability_partial import packable

    def no_space(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(scheduling, "estimate", lambda s: 1.0)
    monkeypatch.setattr(scheduling, "write_json", no_space)
    (task, members), = scheduling.plan(packable(), Store(tmp_path), workers=0).packs
    (line,) = warnings(capsys.readouterr().err)
    assert "not recorded" in line and "No space left on device" in line and len(members) == 2
