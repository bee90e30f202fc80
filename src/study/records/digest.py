"""Digests: a compact, versioned copy of a finished run, enough to redraw its figures and claims.

A digest is a metrics dict holding what figures and claims read (docs/study.md#s5). Episode data
(returns, lengths, epsilon, solve episode) is kept in full. The per-training-step series that are read,
``loss`` and ``grad_norm_total`` (:data:`SERIES`), plus ``train_env_step`` that indexes them, become
their per-agent means over blocks of ``step_stride`` = 20 steps (float32), plus the per-block means of
the per-step mean and variance over agents (``<key>.agent_mean`` / ``.agent_var``); ``train_steps``
keeps each agent's number of training steps. Those are exactly what :mod:`study.records.metrics` computes its
per-step curves from, so a digest and the full metrics give the same figures and verdicts. The
per-parameter-group gradient norms and the loss's variance over agents, which no figure or claim reads,
stay in the full metrics only.
Runs without per-step series (barren plateau, supervised) are small: their digest is their full metrics.
Digests are zip files of .npy arrays compressed with LZMA, float arrays as byte planes, with fixed member
dates so that the same arrays give the same bytes; :func:`load` reads them.

Whoever stores a finished run (:func:`store_run`) writes ``digest.npz`` next to its ``metrics.npz``;
:mod:`study.report` exports the digests of a profile's runs into ``reports/<profile>/digests/``, and
:class:`Digests` serves a sweep's runs from such a folder. :func:`open_results` tells the two kinds of
results folder apart, once, for every caller. A version-1 digest (every per-step series) is read as its
version-2 subset.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import lzma
import os
import sys
import zipfile
import zlib
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..base.errors import one_line
from ..base.fileio import atomic_path
from ..base.paths import project_root, shown_path
from .identity import config_hash, resolve_config
from .metrics import RESOLUTION, STEP_INDEX, TRAIN_STEPS, block_mean, over_agents, training_steps
from .results import Result
from .store import METRICS_FILE, Store, record_derived

DIGEST_VERSION = 2  # bump when the layout changes; readers refuse versions not in READABLE
READABLE = (1, 2)  # version 1 held every per-step series; it is read as its version-2 subset
# the per-step series figures and claims read, each with the over-agents block statistics read of it: the loss's
# mean curve (Fig. 5, claim 6), the gradient norm's mean and variance curves (Figs. 4, 6, 7, 9; docs/study.md#s5)
SERIES = {"loss": ("agent_mean",), "grad_norm_total": ("agent_mean", "agent_var")}
UNREAD = ("grad_norm_variational", "grad_norm_input_scaling", "grad_norm_output_scaling")  # full metrics only
STEP_STRIDE = RESOLUTION  # the resolution of metrics' per-step statistics: digest and full data agree
DIGEST_FILE, INDEX_FILE, MANIFEST_FILE = "digest.npz", "index.json", "manifest.json"
MANIFEST_VERSION = 1


class DigestError(RuntimeError):
    """A digest is missing, of another format version, or does not match its run."""


class MissingDigests(DigestError):
    """A report was asked for a notebook none of whose runs has a digest yet (not a failure of the code)."""


def make(metrics: Mapping[str, Any], stride: int = STEP_STRIDE) -> dict[str, np.ndarray]:
    """The digest of one run's full metrics."""
    if metrics.get("step_stride", 1) != 1:
        raise DigestError("these metrics are already a digest")
    keys = [k for k in (STEP_INDEX, *SERIES) if k in metrics] if stride > 1 and STEP_INDEX in metrics else []
    out = {k: np.asarray(v) for k, v in metrics.items() if k not in keys and not (keys and k in UNREAD)}
    if keys:
        out[TRAIN_STEPS] = training_steps(metrics)
        for key in keys:
            x = np.asarray(metrics[key], dtype=float)
            out[key] = block_mean(x, stride).astype(np.float32)
            if key != STEP_INDEX:
                stats = dict(zip(("agent_mean", "agent_var"), over_agents(x)))
                for stat in SERIES[key]:
                    out[f"{key}.{stat}"] = block_mean(stats[stat], stride).astype(np.float32)
    out["step_stride"] = np.array(stride if keys else 1)
    out["digest_version"] = np.array(DIGEST_VERSION)
    return out


SHUFFLED = "~"  # member "<name>~<dtype>": a float array stored as its byte planes (see save)


def save(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """An npz compressed with LZMA, written atomically, its members dated 1980-01-01 so that the same arrays
    give the same bytes. Float arrays are stored as their byte planes (``<name>~<dtype>``, shape (itemsize,
    *shape)): the slowly varying high bytes then compress together. On the reference's float32 series the two
    take about an eighth off numpy's deflate; :func:`load` undoes the planes."""
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_LZMA) as zf:
        for name, value in arrays.items():
            a = np.asanyarray(value)
            if a.dtype.kind == "f" and a.size:
                a = a.astype(a.dtype.newbyteorder("<"), copy=False)
                name, a = f"{name}{SHUFFLED}{a.dtype.name}", a.reshape(-1).view(np.uint8).reshape(-1, a.itemsize).T
                a = a.reshape((a.shape[0], *np.shape(value)))
            member = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            member.compress_type = zipfile.ZIP_LZMA
            with zf.open(member, "w") as f:
                np.lib.format.write_array(f, a if a.flags.c_contiguous else a.copy(), allow_pickle=False)


def _unshuffled(name: str, planes: np.ndarray) -> tuple[str, np.ndarray]:
    """(name, array) of a member written by save: byte planes back into the float array they came from."""
    if SHUFFLED not in name:
        return name, planes
    name, dtype = name.split(SHUFFLED)
    values = np.ascontiguousarray(planes.reshape(planes.shape[0], -1).T).view(np.dtype(dtype).newbyteorder("<"))
    return name, values.reshape(planes.shape[1:]).astype(np.dtype(dtype), copy=False)


def write(run_dir: str | os.PathLike, metrics: Mapping[str, Any], meta: Mapping | None = None) -> Path:
    """Write the digest of ``metrics`` as <run_dir>/digest.npz (meta.json next to it holds the rest)."""
    path = Path(run_dir) / DIGEST_FILE
    save(path, make(metrics))
    return path


def load(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The arrays of one digest file; refuses another format version, and one that cannot be read names its file."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = dict(_unshuffled(k, z[k]) for k in z.files)
    except FileNotFoundError:
        raise
    except (OSError, ValueError, EOFError, TypeError, zipfile.BadZipFile, zlib.error, lzma.LZMAError) as e:
        raise DigestError(f"{path}: cannot be read ({one_line(e)})") from None
    version = int(arrays.get("digest_version", -1))
    if version not in READABLE:
        raise DigestError(f"{path}: digest format version {version}; this package reads versions "
                          f"{', '.join(map(str, READABLE))}")
    if version == 1:
        arrays = _subset_of_v1(arrays)
    why = layout_problem(arrays)
    if why:
        raise DigestError(f"{path}: {why}")
    return arrays


def _subset_of_v1(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A version-1 digest as version 2: the per-step series and statistics no figure or claim reads are dropped."""
    def read(name: str) -> bool:
        series, _, stat = name.partition(".")
        return series not in UNREAD and not (stat and series in SERIES and stat not in SERIES[series])
    out = {k: v for k, v in arrays.items() if read(k)}
    out["digest_version"] = np.array(DIGEST_VERSION)
    return out


def layout_problem(arrays: Mapping[str, np.ndarray]) -> str | None:
    """Why a digest's arrays do not fit its layout (a series without its block statistics, or shapes that do
    not agree), one phrase; None when they fit."""
    if int(np.asarray(arrays.get("step_stride", 1))) == 1:
        return None
    if STEP_INDEX not in arrays or TRAIN_STEPS not in arrays:
        return f"a strided digest without {STEP_INDEX!r} and {TRAIN_STEPS!r}"
    agents, blocks = np.shape(arrays[STEP_INDEX])
    for key in (k for k in SERIES if k in arrays):
        if np.shape(arrays[key]) != (agents, blocks):
            return f"{key} is not of {agents} agents by {blocks} blocks like {STEP_INDEX}"
        for stat in SERIES[key]:
            if np.shape(arrays.get(f"{key}.{stat}")) != (blocks,):
                return f"{key}.{stat} is missing or not of {blocks} blocks"
    if np.shape(arrays[TRAIN_STEPS]) != (agents,):
        return f"{TRAIN_STEPS} is not one value per agent ({agents})"
    return None


def _same(a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray]) -> bool:
    """Whether two digests hold the same arrays, NaN equal to NaN."""
    return set(a) == set(b) and all(np.array_equal(a[k], b[k], equal_nan=np.asarray(a[k]).dtype.kind in "fc")
                                    for k in a)


def entry_problems(path: Path, meta: Mapping) -> list[tuple[Path, str]]:
    """[(digest.npz, why)] where the digest of entry ``path``, stored before meta.json recorded it, is not the
    digest of the entry's metrics.npz (another run's); one that is gets recorded (docs/store.md). A recorded
    digest is checked by its sha256 on every read (study.records.store)."""
    file = Path(path) / DIGEST_FILE
    if DIGEST_FILE in meta.get("derived", {}) or file.is_symlink() or not file.is_file():
        return []
    try:
        with np.load(Path(path) / METRICS_FILE, allow_pickle=False) as z:
            made = make({k: z[k] for k in z.files})
        arrays = load(file)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, DigestError):
        return []  # unreadable, or of another format version: named by the store's own checks, or made again
    if not _same(arrays, made):
        return [(file, f"is not the digest of this entry's {METRICS_FILE} (another run's?)")]
    record_derived(Path(path), DIGEST_FILE)
    return []


def of_result(result) -> dict[str, np.ndarray]:
    """The digest of a stored run: its digest.npz, or made again from metrics.npz when it has none (stored
    before digests), one of another format version, or one that is not its own (removed with one warning)."""
    path = Path(result.path) / DIGEST_FILE
    for file, why in entry_problems(result.path, result.meta):
        print(f"warning: {file}: {why}; removed, made again from {METRICS_FILE}", file=sys.stderr, flush=True)
        file.unlink(missing_ok=True)
    try:
        return load(path)
    except (FileNotFoundError, DigestError):
        return make(result.metrics)


def match_key(kind: str, config: Any) -> str:
    """The run's store key with the device set to cpu: a digest answers its config on any device."""
    config = resolve_config(kind, config)
    if dataclasses.is_dataclass(config) and hasattr(config, "device"):
        config = dataclasses.replace(config, device="cpu")
    return config_hash(kind, config)


def store_run(store: Store, kind: str, config: Any, metrics: Mapping[str, Any], meta: Mapping | None = None) -> Result:
    """Put one finished run into ``store`` and write its digest next to its metrics (unless the entry,
    stored already, has one)."""
    result = store.put(kind, config, metrics, meta)
    if not (result.path / DIGEST_FILE).exists():
        write(result.path, metrics)
        record_derived(result.path, DIGEST_FILE)
    return result


def is_digest_folder(path: str | os.PathLike) -> bool:
    """True when ``path`` holds exported digests (an index.json written by study.report.export)."""
    return (Path(path) / INDEX_FILE).is_file()


class Digests:
    """A folder of exported digests (``reports/<profile>/digests/``): every run answered from its digest,
    nothing computed."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"Digests({str(self.root)!r})"

    def file(self, spec) -> Path:
        """Where the digest answering the sweep entry ``spec`` is (present or not)."""
        return self.root / f"{match_key(spec.kind, spec.config)}.npz"

    def get(self, spec) -> Result | None:
        """The run answering ``spec`` from its digest, or None when it has none."""
        path = self.file(spec)
        if not path.exists():
            return None
        try:
            info = json.loads(path.with_suffix(".json").read_text())
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise DigestError(f"{path.with_suffix('.json')}: cannot be read ({one_line(e)})") from None
        if not isinstance(info, dict):
            raise DigestError(f"{path.with_suffix('.json')}: not a mapping")
        if info.get("digest_version") not in READABLE:
            raise DigestError(f"{path.with_suffix('.json')}: digest format version {info.get('digest_version')}; "
                              f"this package reads versions {', '.join(map(str, READABLE))}")
        if info.get("kind") != spec.kind or _sidecar(self.root, path.stem)[0] != spec.kind:
            raise DigestError(f"{path.with_suffix('.json')}: a digest of kind {info.get('kind')!r}, the run is "
                              f"{spec.kind!r}")
        return Result(info["kind"], info["key"], path, spec.config, info.get("meta", {}), lambda: load(path),
                      spec=spec)

    def counts(self, sweep) -> dict:
        """Run counts of a sweep served from here, as reproduce records them (nothing computed); MissingDigests,
        naming what to run, where no run has one."""
        have = sum(self.file(spec).exists() for spec in sweep.runs)
        if not have:  # nothing to draw: say what to run instead of failing inside the notebook
            raise MissingDigests(
                f"no digest in {shown_path(self.root)} for any of the {len(sweep.runs)} runs of {sweep.name} at "
                f"profile {sweep.profile!r}: compute them (make run NOTEBOOK={sweep.name} PROFILE={sweep.profile}), "
                f"then make digests PROFILE={sweep.profile}")
        return {"runs": len(sweep.runs), "computed": 0, "cached": have, "source": "digests"}

    def serve(self, sweep) -> tuple[list[Result], dict]:
        """The runs of ``sweep`` that have a digest here, and the run info notebook.compute_or_load returns."""
        out, missing = [], []
        for spec in sweep.runs:
            result = self.get(spec)
            if result is None:
                missing.append(spec.label)
            else:
                out.append(result)
        info = {"sweep": sweep.name, "profile": sweep.profile, "overrides": sweep.shown_overrides,
                "runs": len(sweep.runs), "cached": len(out), "computed": 0, "wall_seconds": 0.0, "source": "digests"}
        print(f"{sweep.name}: {len(out)} of {len(sweep.runs)} runs from the digests in {self.root.name}/")
        if missing:
            info["missing"] = missing
            print(f"no digest ({len(missing)}): " + "; ".join(missing))
        return out, info


# --------------------------------------------------------------------------- the signed reference


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _signed_files(folder: Path) -> list[Path]:
    """What a manifest covers besides the digests: index.json and every claims.json drawn from the folder."""
    return [folder / INDEX_FILE, *sorted((folder.parent / "figures").glob("*/claims.json"))]


def _sidecar(folder: Path, key: str) -> tuple[str, str]:
    """(kind, config hash) of digest ``key``'s sidecar; DigestError unless its config hashes to its name."""
    path = folder / f"{key}.json"
    try:
        info = json.loads(path.read_text())
        kind = info["kind"]
        config_hash_ = match_key(kind, info["config"])
    except (OSError, ValueError, KeyError, TypeError, RecursionError) as e:
        raise DigestError(f"{path}: cannot be read as a digest's sidecar ({one_line(e)})") from None
    if config_hash_ != key:
        raise DigestError(f"{path}: its config hashes to {config_hash_}, not {key}")
    return kind, config_hash_


def write_manifest(folder: str | os.PathLike) -> Path:
    """Sign a digest folder: manifest.json with each digest's kind, config hash and the sha256 of its npz and
    sidecar, and the sha256 of index.json and of each claims.json drawn from it (docs/store.md#the-reference)."""
    folder = Path(folder)
    digests = {}
    for npz in sorted(folder.glob("*.npz")):
        kind, config_hash_ = _sidecar(folder, npz.stem)
        digests[npz.stem] = {"kind": kind, "config_hash": config_hash_, "sha256": _sha256(npz),
                             "json_sha256": _sha256(npz.with_suffix(".json"))}
    files = {str(f.relative_to(folder.parent)): _sha256(f) for f in _signed_files(folder) if f.is_file()}
    manifest = {"manifest_version": MANIFEST_VERSION, "digests": digests, "files": files}
    with atomic_path(folder / MANIFEST_FILE) as tmp:
        tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return folder / MANIFEST_FILE


def read_manifest(folder: str | os.PathLike) -> dict:
    """The manifest of a digest folder; DigestError naming it where it is missing or malformed."""
    path = Path(folder) / MANIFEST_FILE
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise DigestError(f"{path}: missing, so the reference is not signed (sign it: python -m study sign "
                          f"{shown_path(folder)})") from None
    except (OSError, ValueError, RecursionError) as e:
        raise DigestError(f"{path}: cannot be read ({one_line(e)})") from None
    ok = isinstance(manifest, dict) and manifest.get("manifest_version") == MANIFEST_VERSION and all(
        isinstance(manifest.get(k), dict) for k in ("digests", "files"))
    if not ok:
        raise DigestError(f"{path}: not a manifest of version {MANIFEST_VERSION}")
    return manifest


def changed_file(folder: str | os.PathLike, claims: bool = True) -> str | None:
    """The first file of a signed digest folder that is not as its manifest records (a digest, its sidecar,
    index.json or, with ``claims``, a claims.json), one line naming it; None when all are."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    for key, rec in sorted(manifest["digests"].items()):
        for path, sha in ((folder / f"{key}.npz", rec.get("sha256")), (folder / f"{key}.json", rec.get("json_sha256"))):
            if not path.is_file() or _sha256(path) != sha:
                return f"{path}: {'missing' if not path.is_file() else 'changed'} since the reference was signed"
    for npz in sorted(folder.glob("*.npz")):
        if npz.stem not in manifest["digests"]:
            return f"{npz}: not in {MANIFEST_FILE} (the reference was signed without it)"
    for name, sha in sorted(manifest["files"].items()):
        path = folder.parent / name
        if (claims or path.name != "claims.json") and (not path.is_file() or _sha256(path) != sha):
            return f"{path}: {'missing' if not path.is_file() else 'changed'} since the reference was signed"
    return None


def check_signed(folder: str | os.PathLike, claims: bool = True) -> None:
    """DigestError naming the first changed file of a signed digest folder (report, claims, compare and verify
    call it before drawing anything); a folder without a manifest is refused too."""
    why = changed_file(folder, claims)
    if why is not None:
        raise DigestError(f"{why}; nothing is drawn from it (python -m study sign {shown_path(folder)} signs what is "
                          f"there now, once you trust it)")


def reference_digests(profile: str = "paper", default: Path | None = None) -> Path | None:
    """The committed digests of ``profile``: the checkout's reports/<profile>/digests, else the copy that
    `pip install` puts next to params/ (pyproject data-files); ``default`` when neither holds any."""
    try:
        folder = project_root() / "reports" / profile / "digests"
    except FileNotFoundError:
        return default
    return folder if is_digest_folder(folder) else default


def open_results(path: str | os.PathLike) -> Store | Digests:
    """The results folder at ``path``: exported digests where it holds an index.json, else a results store."""
    return Digests(path) if is_digest_folder(path) else Store(path)
