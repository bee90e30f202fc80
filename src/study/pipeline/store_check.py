"""What ``study store check`` reports beyond the store's own entries: everything the scheduler keeps under
``<root>/.partial/`` (a run's config record, checkpoint and agent slices, the pack records) checked against the run
it names, and what no run can use any more; ``repair`` moves the damaged aside. Planning is
:mod:`study.pipeline.scheduling`'s job.
"""
from __future__ import annotations

import contextlib
import os
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ..base.errors import one_line
from ..base.fileio import remove
from ..records import checkpoint, digest
from ..records.identity import config_hash, plain_hash, resolve_config
from ..records.kinds import KINDS
from ..records.kinds import kind as run_kind
from ..records.store import Store, record_derived
from .scheduling import PACKS_DIR, SLICES_FILE, read_json, read_pack_record, read_slices


def check_partial(root: Any) -> tuple[int, list[tuple[Any, str]]]:
    """(files intact, [(file, why)] damaged) of everything under ``<root>/.partial/``: each run's config.json
    hashes to its folder's name, its checkpoint and agent slices name that run, load and fit its config, and every
    pack record is a list of run keys, the members of its pack where the pack's folder records its config."""
    partial = Path(root) / checkpoint.PARTIAL_DIR
    intact, damaged = 0, []
    links = sorted(p for p in [*partial.glob("*"), *(partial / PACKS_DIR).glob("*")] if p.is_symlink())
    damaged += [(p, "a symbolic link (never followed)") for p in links]
    for folder in sorted(p for p in partial.glob("*") if p.is_dir() and p.name != PACKS_DIR and p not in links):
        n, bad = _check_folder(folder)
        intact, damaged = intact + n, damaged + bad
    for record in sorted(p for p in (partial / PACKS_DIR).glob("*.json") if p not in links):
        try:
            _check_pack_members(partial, record, read_pack_record(record))
            intact += 1
        except Exception as e:
            damaged.append((record, one_line(e)))
    return intact, damaged


def _check_pack_members(partial: Path, record: Path, keys: list[str]) -> None:
    """ValueError where the folder of the pack a record is named after holds a config of other members."""
    for member_kind in (k for k in KINDS if run_kind(k).pack_kind):
        pack_kind = run_kind(member_kind).pack_kind
        config_file = partial / f"{pack_kind}-{record.stem}" / checkpoint.CONFIG_FILE
        if config_file.is_file() and not config_file.is_symlink():
            pack = resolve_config(pack_kind, read_json(config_file)["config"])
            if [config_hash(member_kind, m) for m in pack.members] != keys:
                raise ValueError(f"its members are not those of the pack {pack_kind}-{record.stem}")


def _check_folder(folder: Path) -> tuple[int, list[tuple[Path, str]]]:
    """check_partial of one run's folder ``<root>/.partial/<kind>-<hash>/``."""
    kind, _, key = folder.name.rpartition("-")
    intact, damaged, config = 0, [], None
    record = folder / checkpoint.CONFIG_FILE
    if os.path.lexists(record):
        try:
            rec = read_json(record)
            if not isinstance(rec, dict) or rec.get("kind") != kind or "config" not in rec:
                raise ValueError(f"not {{kind: {kind}, config: ...}}")
            if plain_hash(kind, rec["config"]) != key:
                raise ValueError("does not hash to the folder name")
            config = resolve_config(kind, rec["config"])
            intact += 1
        except Exception as e:
            damaged.append((record, one_line(e)))
    ck = folder / checkpoint.CHECKPOINT_FILE
    if os.path.lexists(ck):
        try:
            state = checkpoint.read_file(ck, checkpoint.folder_run(folder))
            fits = getattr(sys.modules[type(run_kind(kind)).__module__], "check_state", None)  # the kind's module
            if config is not None and fits is not None:
                fits(config, state)
            intact += 1
        except Exception as e:
            damaged.append((ck, f"cannot be resumed ({one_line(e)})"))
    slices = folder / SLICES_FILE
    if os.path.lexists(slices):
        try:
            read_slices(slices, config.agents if config is not None else None)
            intact += 1
        except Exception as e:
            damaged.append((slices, one_line(e)))
    return intact, damaged


def orphans(store: Store) -> list[tuple[Path, str]]:
    """(path, why) of what under ``.partial/`` no run can use any more: the folder of a run that is stored, a pack
    record all of whose members are stored, a pack's folder that no pack record plans (docs/store.md)."""
    partial, out = store.root / checkpoint.PARTIAL_DIR, []
    stored = {p.name for k in _kinds(store) for p in (store.root / k).iterdir() if p.is_dir()}
    records = {p.stem for p in (partial / PACKS_DIR).glob("*.json")}
    pack_kinds = {run_kind(k).pack_kind for k in _kinds(store, registered=True)} - {None}
    for folder in sorted(p for p in partial.glob("*-*") if p.is_dir() and not p.is_symlink()):
        kind, _, key = folder.name.rpartition("-")
        if (store.root / kind / key).is_dir():
            out.append((folder, "orphaned: its run is stored"))
        elif kind in pack_kinds and key not in records:
            out.append((folder, "orphaned: no pack record plans this pack"))
    for record in sorted((partial / PACKS_DIR).glob("*.json")):
        with contextlib.suppress(OSError, ValueError):
            if set(read_pack_record(record)) <= stored:
                out.append((record, "orphaned: every member of the pack is stored"))
    return out


def _kinds(store: Store, registered: bool = False) -> list[str]:
    """The kinds with a folder in the store (``registered``: every kind this package knows, too)."""
    found = [p.name for p in store.root.glob("[!.]*") if p.is_dir()]
    return sorted(set(found) | (set(KINDS) if registered else set()))


def check_store(store: Store, repair: bool = False) -> Any:
    """What ``study store check`` reports: :meth:`Store.check` of every entry plus everything under
    ``.partial/``; ``repair`` also moves damaged ``.partial/`` files aside and writes damaged digests again."""
    report = store.check(repair=repair, derived=digest.entry_problems)
    for file in report.rewritten:
        if file.name == digest.DIGEST_FILE:
            with contextlib.suppress(OSError, ValueError, zipfile.BadZipFile), \
                    np.load(file.parent / "metrics.npz", allow_pickle=False) as z:
                digest.write(file.parent, {name: z[name] for name in z.files})
                record_derived(file.parent, digest.DIGEST_FILE)
    report.partial, damaged = check_partial(store.root)
    damaged_paths = {p for p, _ in damaged}
    for path, why in orphans(store):
        if path not in damaged_paths:
            report.orphaned.append((path, why))
            if repair:
                remove(path)
    for path, why in damaged:
        report.damaged.append((path, why))
        if repair and checkpoint.quarantine(path, why, quiet=True) is not None:
            report.quarantined.append(path)
    return report
