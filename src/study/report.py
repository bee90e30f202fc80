"""`study report`: every figure, claims table, HTML export and summary.md redrawn from digests.

``reports/<profile>/digests/`` is the committed reference: one ``<key>.npz`` digest
(:mod:`study.digest`) and one ``<key>.json`` (kind, resolved config, meta) per run, and an
``index.json``. :func:`export` fills it from a results store; :func:`report` executes the
notebooks with that folder as their ``results_dir``, and :func:`study.notebook.run` then serves
every run from its digest (:func:`results_from_digests`): no store and no training needed.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import digest
from .config import ConfigError
from .errors import one_line
from .fileio import write_json

DIGESTS = "digests"


class DigestResult:
    """One run served from an exported digest; quacks like :class:`study.store.Result`."""

    def __init__(self, path: Path, config: Any, info: dict):
        self.path, self.config, self.info = Path(path), config, info
        self.kind, self.key, self.meta = info["kind"], info["key"], info.get("meta", {})
        self.cached = True
        self._metrics: dict[str, np.ndarray] | None = None

    @property
    def metrics(self) -> dict[str, np.ndarray]:
        if self._metrics is None:
            self._metrics = digest.load(self.path)
        return self._metrics

    def __getitem__(self, name: str) -> np.ndarray:
        return self.metrics[name]

    def __repr__(self) -> str:
        return f"DigestResult({self.kind}/{self.key})"


def _stored(store, spec):
    """The stored result answering a sweep entry, whichever device it ran on."""
    import dataclasses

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
    from .config import to_dict

    arrays = digest.of_result(result)
    key = digest.match_key(spec.kind, spec.config)
    path = folder / f"{key}.npz"
    digest.save(path, arrays)
    info = {"kind": spec.kind, "key": result.key, "config": to_dict(result.config), "meta": result.meta,
            "digest_version": digest.DIGEST_VERSION, "step_stride": int(arrays["step_stride"])}
    write_json(folder / f"{key}.json", info, sort_keys=True, default=str)
    return {"label": spec.label, "bytes": path.stat().st_size}


def _kept_index(folder: Path, profile: str, names: list[str]) -> dict[str, Any]:
    """The folder's index without what ``names`` contributed (they are about to be exported again)."""
    from .reproduce import notebook_names

    old = json.loads((folder / digest.INDEX_FILE).read_text()) if digest.is_digest_folder(folder) else {}
    if old.get("digest_version") != digest.DIGEST_VERSION or old.get("profile") != profile:
        old = {}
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

    The digests of other notebooks already in folder are kept; those of no notebook are removed."""
    from .notebook import load, project_root, resolve_dir
    from .reproduce import available_notebooks
    from .store import Store

    store = Store(resolve_dir(results))
    folder = resolve_dir(folder or Path("reports") / profile / DIGESTS)
    folder.mkdir(parents=True, exist_ok=True)
    names = notebooks or available_notebooks(project_root())
    index = _kept_index(folder, profile, names)
    for name in names:
        for spec in load(name, profile).runs:
            result = _stored(store, spec)
            if result is None:
                index["missing"].append(f"{name}: {spec.label}")
                continue
            key = digest.match_key(spec.kind, spec.config)
            shared = index["runs"].get(key, {}).get("notebooks", [])
            index["runs"][key] = {**export_run(folder, spec, result), "notebooks": list(dict.fromkeys([*shared, name]))}
    write_json(folder / digest.INDEX_FILE, index, sort_keys=True, default=str)
    _prune(folder, index["runs"])
    total = sum(r["bytes"] for r in index["runs"].values())
    print(f"[report] {len(index['runs'])} digests ({total / 1e6:.1f} MB) in {folder}; "
          f"{len(index['missing'])} runs not in {results}")
    return folder / digest.INDEX_FILE


def _digest_path(folder: Path, spec) -> Path:
    return folder / f"{digest.match_key(spec.kind, spec.config)}.npz"


def digest_counts(sweep, folder: str | os.PathLike) -> dict:
    """Run counts of a sweep served from digests, as reproduce records them (nothing computed); MissingDigests,
    naming what to run, where no run has one."""
    from .notebook import shown_path

    have = sum(_digest_path(Path(folder), spec).exists() for spec in sweep.runs)
    if not have:  # nothing to draw: say what to run instead of failing inside the notebook
        raise digest.MissingDigests(
            f"no digest in {shown_path(folder)} for any of the {len(sweep.runs)} runs of {sweep.name} at profile "
            f"{sweep.profile!r}: compute them (make run NOTEBOOK={sweep.name} PROFILE={sweep.profile}), "
            f"then make digests PROFILE={sweep.profile}")
    return {"runs": len(sweep.runs), "computed": 0, "cached": have, "source": "digests"}


def _read_info(path: Path) -> dict:
    """The json sidecar of a digest; refuses another format version."""
    sidecar = path.with_suffix(".json")
    try:
        info = json.loads(sidecar.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise digest.DigestError(f"{sidecar}: cannot be read ({one_line(e)})") from None
    if not isinstance(info, dict):
        raise digest.DigestError(f"{sidecar}: not a mapping")
    if info.get("digest_version") != digest.DIGEST_VERSION:
        raise digest.DigestError(f"{path.with_suffix('.json')}: digest format version {info.get('digest_version')}; "
                                 f"this package reads version {digest.DIGEST_VERSION}")
    return info


def results_from_digests(sweep, folder: str | os.PathLike):
    """The runs of ``sweep`` from an exported digest folder, as notebook.run returns them; missing runs are left out."""
    from .notebook import RunResult

    folder = Path(folder)
    out, missing = [], []
    for spec in sweep.runs:
        path = _digest_path(folder, spec)
        if path.exists():
            out.append(RunResult(spec, DigestResult(path, spec.config, _read_info(path))))
        else:
            missing.append(spec.label)
    info = {"sweep": sweep.name, "profile": sweep.profile, "runs": len(sweep.runs), "cached": len(out),
            "computed": 0, "wall_seconds": 0.0, "source": "digests"}
    print(f"{sweep.name}: {len(out)} of {len(sweep.runs)} runs from the digests in {folder.name}/")
    if missing:
        info["missing"] = missing
        print(f"no digest ({len(missing)}): " + "; ".join(missing))
    return out, info


def report(profile: str = "paper", reports: str | os.PathLike = "reports", export_from: str | os.PathLike | None = None,
           notebooks: list[str] | None = None, progress: bool = True) -> Path:
    """Redraw reports/<profile>/ from reports/<profile>/digests (exported first from export_from if given)."""
    from .notebook import resolve_dir
    from .reproduce import reproduce

    folder = resolve_dir(reports) / profile / DIGESTS
    if export_from is not None:
        export(profile, export_from, folder, notebooks)
    if not digest.is_digest_folder(folder):
        raise ConfigError(f"--profile {profile!r}: no digests in {folder} (export them with --export RESULTS_DIR)")
    index = json.loads((folder / digest.INDEX_FILE).read_text())
    t0 = time.perf_counter()
    path = reproduce(profile, reports=reports, results=folder, notebooks=notebooks or index["notebooks"],
                     progress=progress)
    print(f"[report] redrawn from digests in {time.perf_counter() - t0:.0f} s")
    return path
