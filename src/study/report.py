"""`study report`: every figure, claims table, HTML export and summary.md redrawn from digests.

``reports/<profile>/digests/`` is the committed reference: one ``<key>.npz`` digest
(:mod:`study.records.digest`) and one ``<key>.json`` (kind, resolved config, meta) per run, and an
``index.json``. :func:`export` fills it from a results store; :func:`report` executes the
notebooks with that folder as their ``results_dir``, and :func:`study.notebook.compute_or_load` then serves
every run from its digest (:class:`study.records.digest.Digests`): no store and no training needed.
"""
from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Any

from .base.config import ConfigError, to_dict
from .base.fileio import write_json
from .base.paths import project_root, resolve_dir
from .judging.claims_table import update_readme
from .notebook import load
from .records import digest
from .records.store import Store
from .reproduce import available_notebooks, notebook_names, reproduce

DIGESTS = "digests"


def _stored(store, spec):
    """The stored result answering a sweep entry, whichever device it ran on."""
    configs = [spec.config]
    if hasattr(spec.config, "device"):
        configs += [dataclasses.replace(spec.config, device=d) for d in ("cpu", "cuda") if d != spec.config.device]
    for config in configs:
        result = store.get(spec.kind, config)
        if result is not None:
            return result
    return None


def export_run(folder: Path, spec, result) -> dict:
    """Write the digest and the json sidecar of one stored run into folder; returns its index entry."""
    arrays = digest.of_result(result)
    key = digest.match_key(spec.kind, spec.config)
    path = folder / f"{key}.npz"
    digest.save(path, arrays)
    info = {"kind": spec.kind, "key": result.key, "config": to_dict(result.config), "meta": result.meta,
            "digest_version": digest.DIGEST_VERSION, "step_stride": int(arrays["step_stride"])}
    write_json(folder / f"{key}.json", info, sort_keys=True, default=str)
    return {"label": spec.label, "bytes": path.stat().st_size}


def _previous_index(folder: Path, profile: str) -> dict[str, Any]:
    """The folder's index as last exported, or {} where it holds another profile or digest version."""
    old = json.loads((folder / digest.INDEX_FILE).read_text()) if digest.is_digest_folder(folder) else {}
    if old.get("digest_version") != digest.DIGEST_VERSION or old.get("profile") != profile:
        return {}
    return old


def _kept_index(old: dict[str, Any], profile: str, names: list[str]) -> dict[str, Any]:
    """The previous index without what ``names`` contributed (they are about to be exported again)."""
    runs = {}
    for key, entry in old.get("runs", {}).items():
        keep = [n for n in entry.get("notebooks", []) if n not in names]
        if keep:
            runs[key] = {**entry, "notebooks": keep}
    listed = set(old.get("notebooks", [])) | set(names)
    return {"digest_version": digest.DIGEST_VERSION, "profile": profile,
            "notebooks": [n for n in notebook_names() if n in listed] + sorted(listed - set(notebook_names())),
            "exported": time.strftime("%Y-%m-%d %H:%M:%S"), "runs": runs,
            "missing": [m for m in old.get("missing", []) if m.split(":")[0] not in names]}


def _prune(folder: Path, keys) -> None:
    """Remove digests no index entry refers to (runs of an older config), so the folder holds one profile."""
    for path in folder.glob("*.npz"):
        if path.stem not in keys:
            path.unlink()
            path.with_suffix(".json").unlink(missing_ok=True)


def export(profile: str, results: str | os.PathLike = "results", folder: str | os.PathLike | None = None,
           notebooks: list[str] | None = None) -> Path:
    """Digest every stored run of the notebooks' sweeps under ``profile`` into folder; returns index.json.

    The digests of other notebooks already in folder are kept; those of no notebook are removed. A run
    not in the store whose digest this folder already holds keeps it: the digest's name is the hash of
    the run's whole config, so it is that run's result, and a results store that did not survive (a new
    machine, a fresh clone) costs nothing already exported. The folder is signed as exported
    (docs/store.md#the-reference)."""
    store = Store(resolve_dir(results))
    folder = resolve_dir(folder or Path("reports") / profile / DIGESTS)
    folder.mkdir(parents=True, exist_ok=True)
    names = notebooks or available_notebooks(project_root())
    previous = _previous_index(folder, profile)
    index, kept = _kept_index(previous, profile, names), 0
    for name in names:
        for spec in load(name, profile).runs:
            key = digest.match_key(spec.kind, spec.config)
            result, old = _stored(store, spec), previous.get("runs", {}).get(key, {})
            if result is not None:
                entry = export_run(folder, spec, result)
            elif (folder / f"{key}.npz").exists():  # its digest is this run's, whichever notebook listed it
                entry = {k: v for k, v in old.items() if k != "notebooks"} or {
                    "label": spec.label, "bytes": (folder / f"{key}.npz").stat().st_size}
                kept += 1
            else:
                index["missing"].append(f"{name}: {spec.label}")
                continue
            shared = index["runs"].get(key, {}).get("notebooks", [])
            index["runs"][key] = {**entry, "notebooks": list(dict.fromkeys([*shared, name]))}
    write_json(folder / digest.INDEX_FILE, index, sort_keys=True, default=str)
    _prune(folder, index["runs"])
    digest.write_manifest(folder)  # signed as exported; report signs it again with the claims it draws
    total = sum(r["bytes"] for r in index["runs"].values())
    print(f"[report] {len(index['runs'])} digests ({total / 1e6:.1f} MB) in {folder}, {kept} of them kept from "
          f"the last export; {len(index['missing'])} runs not in {results}")
    return folder / digest.INDEX_FILE


def report(profile: str = "paper", reports: str | os.PathLike = "reports", export_from: str | os.PathLike | None = None,
           notebooks: list[str] | None = None, progress: bool = True) -> Path:
    """Redraw reports/<profile>/ from reports/<profile>/digests (exported first from export_from if given)."""
    folder = resolve_dir(reports) / profile / DIGESTS
    if export_from is not None:
        export(profile, export_from, folder, notebooks)
    elif not digest.is_digest_folder(folder):
        folder = digest.reference_digests(profile, folder)
    if not digest.is_digest_folder(folder):
        raise ConfigError(f"--profile {profile!r}: no digests in {folder} (export them with --export RESULTS_DIR)")
    if export_from is None:
        digest.check_signed(folder)  # an edited digest or claims.json is named before anything is drawn
    index = json.loads((folder / digest.INDEX_FILE).read_text())
    t0 = time.perf_counter()
    path = reproduce(profile, reports=reports, results=folder, notebooks=notebooks or index["notebooks"],
                     progress=progress)
    print(f"[report] redrawn from digests in {time.perf_counter() - t0:.0f} s")
    _sign(folder, exported=export_from is not None)
    _update_readme(path.parent)
    return path


def _sign(folder: Path, exported: bool) -> None:
    """Sign the digests and the claims drawn from them where they were just exported; otherwise name a claims.json
    this redraw changed (docs/store.md#the-reference)."""
    if exported:
        print(f"[report] signed: {digest.write_manifest(folder)}")
    elif (why := digest.changed_file(folder)) is not None:
        print(f"[report] note: {why}; `report --export` or `python -m study sign` signs it")


def _update_readme(out: Path) -> None:
    """The checkout's README claims table and counts, rewritten when ``out`` is its reports/paper/."""
    try:
        root = project_root()
    except FileNotFoundError:  # an installed package: no README to keep
        return
    if out.resolve() == (root / "reports" / "paper").resolve() and update_readme(root / "README.md", out,
                                                                                   notebook_names()):
        print(f"[report] README claims table rewritten from {out / 'figures'}")
