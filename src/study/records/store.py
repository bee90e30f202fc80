"""Results store: one directory per run, keyed by a hash of its kind and resolved config.

Layout: ``<root>/<kind>/<hash>/`` with ``config.json`` (kind and resolved
config), ``meta.json`` (seed, package versions, git commit, host, times, and the
sha256, size and array names of the metrics file) and ``metrics.npz``. A run is
written into ``<root>/<kind>/.tmp-<hash>-<pid>-<rand>`` and renamed into place,
so a process killed while writing leaves only a temp dir, which is never read
and is removed once stale. Every read verifies the entry; a damaged one is moved
to ``<root>/.quarantine/`` and reads as missing. ``<root>/.locks/`` holds one
lock file per run key, so that concurrent sweeps compute a run once, and
``<root>/.partial/`` the checkpoints of runs in progress (study.records.checkpoint) and the records of packs
and shards (study.pipeline.scheduling). :meth:`Store.check` verifies all of it, digests included.
"""
from __future__ import annotations

import contextlib
import dataclasses
import errno
import functools
import hashlib
import importlib.metadata
import io
import json
import os
import platform
import re
import secrets
import shutil
import socket
import subprocess
import sys
import time
import zipfile
import zlib
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np

from ..base.config import from_dict, to_dict
from ..base.errors import one_line
from ..base.fileio import atomic_path, no_symlink, write_json
from .identity import HASH_CHARS, canonical_json, config_hash, plain_hash, resolve_config
from .kinds import config_class
from .results import Arrays, Result

try:
    import fcntl
except ImportError:  # not POSIX
    fcntl = None

_KEY = re.compile(f"[0-9a-f]{{{HASH_CHARS}}}")  # the name of an entry's folder
TMP_PREFIX = ".tmp-"
CONFIG_FILE, META_FILE, METRICS_FILE = "config.json", "meta.json", "metrics.npz"
QUARANTINE, LOCKS = ".quarantine", ".locks"  # damaged entries moved aside; one lock file per run key
STALE_TEMP_S = 600.0  # a temp dir untouched this long belongs to a writer that died


DQN_ARRAYS = ("returns", "lengths", "epsilon", "solved_episode", "agent_steps", "loss", "train_env_step",
              "wall_seconds")  # study.trainers.dqn's metrics
ARRAYS: dict[str, tuple[str, ...]] = {  # the metrics every stored run of a kind holds: an entry without one is damaged
    "dqn": DQN_ARRAYS, "dqn_shard": DQN_ARRAYS, "dqn_pack": DQN_ARRAYS,
    "barren_plateau": ("qubits", "grad_norm", "loss"), "supervised": ("qubits",),
}


def required_arrays(name: str) -> tuple[str, ...]:
    """The metrics every stored run of kind ``name`` holds (none for a kind not listed here)."""
    return ARRAYS.get(name, ())


class StoreError(RuntimeError):
    """The store holds something inconsistent with what was asked for."""


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def environment_meta() -> dict:
    """Versions, git commit and host of this process (computed once per process)."""
    versions = {"python": platform.python_version()}
    for name, dist in [("torch", "torch"), ("numpy", "numpy"), ("gymnasium", "gymnasium"),
                       ("pennylane", "pennylane"), ("study", "qrl-study")]:
        v = _version(dist)
        if v is not None:
            versions[name] = v
    commit = dirty = None
    src = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=10)
        if out.returncode == 0:
            commit = out.stdout.strip()
            st = subprocess.run(["git", "-C", str(src), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10)
            dirty = bool(st.stdout.strip()) if st.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        pass
    return {"versions": versions, "git_commit": commit, "git_dirty": dirty,
            "host": socket.gethostname(), "platform": platform.platform(), "machine": machine()}


def machine() -> dict[str, str]:
    """What decides the bits besides the versions: CPU model, torch's SIMD level and BLAS."""
    import torch  # loads only where a run records its machine (torch is already loaded by then)

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    blas = "mkl" if torch.backends.mkl.is_available() else "other"
    return {"cpu": cpu, "simd": torch.backends.cpu.get_cpu_capability(), "blas": blas,
            "arch": platform.machine()}



def _reader(path: Path):
    """What reads a stored run's metrics.npz (a Result calls it on first access)."""
    def read() -> Arrays:
        try:
            with np.load(path / METRICS_FILE, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise StoreError(f"{path / METRICS_FILE}: cannot be read ({one_line(e)}); "
                             f"`python -m study store check --repair` moves it aside") from None
    return read


# --------------------------------------------------------------------------- verification


class Damaged(Exception):
    """A stored entry failed verification (the message says why); it is never served."""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _npz_arrays(path: Path) -> list[str]:
    with zipfile.ZipFile(path) as z:
        return sorted(n[: -len(".npy")] if n.endswith(".npy") else n for n in z.namelist())


def metrics_record(path: Path) -> dict:
    """What meta.json records of metrics.npz: its sha256, size and array names."""
    return {"sha256": _sha256(path), "bytes": path.stat().st_size, "arrays": _npz_arrays(path)}


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except RecursionError:
        raise Damaged(f"{path.name} is nested too deeply") from None
    except UnicodeDecodeError:
        raise Damaged(f"{path.name} is not text") from None
    except json.JSONDecodeError as e:
        raise Damaged(f"{path.name} is not valid JSON ({e.msg}, line {e.lineno} column {e.colno})") from None


_VERIFIED: set[tuple] = set()  # (path, sizes and mtimes of its files) already verified by this process


def _stamp(path: Path) -> tuple:
    return (str(path),) + tuple((s.st_size, s.st_mtime_ns) for s in
                                (os.stat(path / n) for n in (CONFIG_FILE, META_FILE, METRICS_FILE)))


def _check_metrics(path: Path, meta: dict) -> dict | None:
    """Raise Damaged unless metrics.npz matches meta's record; a legacy entry (no record) is
    verified by loading it whole, and its record is returned for meta.json."""
    npz = path / METRICS_FILE
    rec = meta.get("metrics_file")
    if rec is None:
        try:
            with np.load(npz, allow_pickle=False) as z:
                for k in z.files:
                    z[k]
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise Damaged(f"{METRICS_FILE} cannot be read ({one_line(e)})") from None
        return metrics_record(npz)
    if npz.stat().st_size != rec["bytes"]:
        raise Damaged(f"{METRICS_FILE} has {npz.stat().st_size} bytes, {META_FILE} records {rec['bytes']}")
    if _sha256(npz) != rec["sha256"]:
        raise Damaged(f"{METRICS_FILE} does not match the sha256 in {META_FILE}")
    try:
        names = _npz_arrays(npz)
    except (OSError, zipfile.BadZipFile) as e:
        raise Damaged(f"{METRICS_FILE} is not an npz archive ({one_line(e)})") from None
    if names != sorted(rec["arrays"]):
        raise Damaged(f"{METRICS_FILE} holds arrays {names}, {META_FILE} records {sorted(rec['arrays'])}")
    return None


def _check_arrays(kind: str, names: list[str]) -> None:
    lacking = [a for a in required_arrays(kind) if a not in names]
    if lacking:
        raise Damaged(f"{METRICS_FILE} lacks {', '.join(lacking)}, which every {kind} run holds")


def _is_record(rec: Any, arrays: bool = False) -> bool:
    """Whether ``rec`` is what meta.json records of a file: its sha256, size (and array names)."""
    ok = isinstance(rec, dict) and isinstance(rec.get("sha256"), str) and type(rec.get("bytes")) is int
    names = rec.get("arrays") if ok else None
    return ok and (not arrays or (isinstance(names, list) and all(isinstance(a, str) for a in names)))


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _check_meta(meta: Any, kind: str, key: str) -> None:
    """Raise Damaged unless meta.json is a mapping that names this entry's run (kind and key) and whose file
    records have their types (docs/store.md#what-the-store-guarantees)."""
    if not isinstance(meta, dict):
        raise Damaged(f"{META_FILE} is not a mapping")
    if meta.get("kind") != kind or meta.get("key") != key:
        raise Damaged(f"{META_FILE} names the run {_shown(meta.get('kind'))}/{_shown(meta.get('key'))}, "
                      f"not {kind}/{key} (another run's files?)")
    if "metrics_file" in meta and not _is_record(meta["metrics_file"], arrays=True):
        raise Damaged(f"{META_FILE}: metrics_file record is malformed")
    derived = meta.get("derived", {})
    if not (isinstance(derived, dict) and all(_is_record(r) for r in derived.values())):
        raise Damaged(f"{META_FILE}: derived record is malformed")


def verify_entry(path: Path, kind: str, key: str, full: bool = False) -> tuple[dict, dict]:
    """(config.json, meta.json) of a complete, intact entry; raise Damaged naming what is wrong.

    ``full`` verifies the files again even where this process verified them before, and leaves the derived
    copies (digest.npz) to the caller (store check reports them; a read removes an unreadable one)."""
    if path.is_symlink():
        raise Damaged("a symbolic link, never followed")
    if not path.is_dir():
        raise Damaged("not a folder")
    links = [n for n in (CONFIG_FILE, META_FILE, METRICS_FILE) if (path / n).is_symlink()]
    if links:
        raise Damaged(f"{', '.join(links)}: a symbolic link, never followed")
    missing = [n for n in (CONFIG_FILE, META_FILE, METRICS_FILE) if not (path / n).is_file()]
    if len(missing) == 3:
        raise Damaged("empty folder")
    if missing:
        raise Damaged(f"missing {', '.join(missing)}")
    stamp = _stamp(path)
    stored, meta = _read_json(path / CONFIG_FILE), _read_json(path / META_FILE)
    if not isinstance(stored, dict) or set(stored) != {"kind", "config"} or stored["kind"] != kind:
        raise Damaged(f"{CONFIG_FILE} is not {{kind: {kind}, config: ...}}")
    if plain_hash(kind, stored["config"]) != key:
        raise Damaged(f"{CONFIG_FILE} does not hash to the folder name (edited by hand?)")
    _check_meta(meta, kind, key)
    if full or stamp not in _VERIFIED:
        record = _check_metrics(path, meta)
        _check_arrays(kind, (record or meta["metrics_file"])["arrays"])
        if record is not None:  # upgrade a legacy entry in place; best effort
            meta = {**meta, "metrics_file": record}
            with contextlib.suppress(OSError):
                write_json(path / META_FILE, meta, sort_keys=True, default=str)
        if not full:
            _check_derived(path, meta)
        _VERIFIED.add(_stamp(path))
    return stored, meta


def derived_problems(path: Path, meta: dict) -> list[tuple[Path, str]]:
    """(file, why) of each derived copy of entry ``path`` (every npz beside metrics.npz, such as study.records.digest's
    digest.npz) that is not the copy meta.json records (its sha256 and size) or, where unrecorded (stored before
    the record), cannot be read whole: every array decompressed, CRCs checked."""
    out, recorded = [], meta.get("derived", {})
    for file in sorted(path.glob("*.npz")):
        if file.name == METRICS_FILE:
            continue
        if file.is_symlink():
            out.append((file, "a symbolic link, never followed"))
            continue
        if file.name in recorded:
            rec = recorded[file.name]
            if file.stat().st_size != rec["bytes"] or _sha256(file) != rec["sha256"]:
                out.append((file, f"is not the copy {META_FILE} records (another run's?)"))
            continue
        try:
            with np.load(file, allow_pickle=False) as z:
                for name in z.files:
                    z[name]
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
            out.append((file, f"cannot be read ({one_line(e)})"))
    return out


def record_derived(path: Path, name: str) -> None:
    """Record the sha256 and size of the derived copy ``name`` of entry ``path`` in its meta.json, so that every
    read checks it is this entry's (docs/store.md#what-the-store-guarantees); best effort."""
    with contextlib.suppress(OSError, Damaged):
        meta = _read_json(path / META_FILE)
        if isinstance(meta, dict) and isinstance(meta.get("derived", {}), dict):
            file = path / name
            meta["derived"] = {**meta.get("derived", {}), name: {"sha256": _sha256(file), "bytes": file.stat().st_size}}
            write_json(path / META_FILE, meta, indent=2, sort_keys=True, default=str, allow_nan=False)


def _check_derived(path: Path, meta: dict) -> None:
    """Remove a derived copy that is unreadable or not the recorded one: it is made again from metrics.npz, which
    stays the entry's one source."""
    for file, why in derived_problems(path, meta):
        with contextlib.suppress(OSError):
            file.unlink()
        _warn(f"{file}: {why}; removed, it is made again from {METRICS_FILE}")


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr, flush=True)


@dataclasses.dataclass
class CheckReport:
    """What `store check` found: intact entries, damaged files (path, why), what repair did, intact files of
    runs in progress (.partial/), files that are not runs, and stale temp dirs."""

    intact: int = 0
    damaged: list[tuple[Path, str]] = dataclasses.field(default_factory=list)
    quarantined: list[Path] = dataclasses.field(default_factory=list)  # moved to .quarantine/
    rewritten: list[Path] = dataclasses.field(default_factory=list)  # derived copies removed, made again
    partial: int = 0
    ignored: list[Path] = dataclasses.field(default_factory=list)
    orphaned: list[tuple[Path, str]] = dataclasses.field(default_factory=list)  # of .partial/, no run uses them
    repaired: bool = False
    temp_removed: list[Path] = dataclasses.field(default_factory=list)

    def left(self) -> int:
        """Damaged files that repair has not dealt with."""
        return len(self.damaged) - len(self.quarantined) - len(self.rewritten)

    def lines(self) -> list[str]:
        done = {**{p: " (moved aside)" for p in self.quarantined},
                **{p: f" (removed; made again from {METRICS_FILE})" for p in self.rewritten}}
        out = [f"{p}: {why}{done.get(p, '')}" for p, why in self.damaged]
        out += [f"{p}: not a run (ignored)" for p in self.ignored]
        fate = " (removed)" if self.repaired else "; --repair removes it"
        out += [f"{p}: {why}{fate}" for p, why in self.orphaned]
        out += [f"{p}: stale temporary folder removed" for p in self.temp_removed]
        left = self.left()
        out.append(f"{self.intact} intact, {len(self.damaged)} damaged"
                   + (f" ({left} left in place; --repair moves them aside)" if left else "")
                   + f", {self.partial} files of runs in progress intact"
                   + (f", {len(self.orphaned)} left over from runs no plan uses" if self.orphaned else "")
                   + f", {len(self.temp_removed)} stale temporary folders removed")
        return out


class Store:
    """A directory of completed runs, ``<root>/<kind>/<hash>``; safe for concurrent writers.

    Every read verifies the entry (config hash, checksum and array names of metrics.npz); one that
    fails is moved to ``<root>/.quarantine/`` with a one-line warning and reads as missing, so a
    sweep computes it again. ``lock`` gives one process at a time a run key.
    """

    def __init__(self, root: str | os.PathLike = "results"):
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"Store({str(self.root)!r})"

    def key(self, kind: str, config: Any) -> str:
        return config_hash(kind, config)

    def path(self, kind: str, config: Any) -> Path:
        return self.root / kind / self.key(kind, config)

    def contains(self, kind: str, config: Any) -> bool:
        return self.get(kind, config) is not None

    def get(self, kind: str, config: Any) -> Result | None:
        """The stored, verified result of this run, or None (damaged entries are moved aside)."""
        config = resolve_config(kind, config)
        key = config_hash(kind, config)
        path = self.root / kind / key
        if not os.path.lexists(path):
            return None
        return self._load(path, kind, key, expected=config)

    def _load(self, path: Path, kind: str, key: str, expected: Any = None) -> Result | None:
        try:
            stored, meta = verify_entry(path, kind, key)
        except (Damaged, OSError) as e:
            self._quarantine(path, kind, key, str(e) if isinstance(e, Damaged) else one_line(e))
            return None
        if expected is not None:
            if canonical_json(stored) != canonical_json({"kind": kind, "config": to_dict(expected)}):
                raise StoreError(f"{path}: config.json does not match the requested config (hash collision?)")
            return Result(kind, key, path, expected, meta, _reader(path))
        config = stored["config"]
        try:
            config = from_dict(config_class(kind), config)
        except Exception:  # kind not registered here, or its config changed: keep the plain dict
            pass
        return Result(kind, key, path, config, meta, _reader(path))

    def _aside(self, path: Path, name: str) -> Path:
        """Rename ``path`` (a symbolic link itself, never its target) into <root>/.quarantine/<name>-<time>-<tag>;
        OSError where it cannot."""
        dest = self.root / QUARANTINE / f"{name}-{time.strftime('%Y%m%dT%H%M%S')}-{secrets.token_hex(2)}"
        no_symlink(dest.parent)
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.rename(path, dest)
        return dest

    def _move_aside(self, path: Path, name: str) -> Path | None:
        """:meth:`_aside`, or None where it cannot."""
        try:
            return self._aside(path, name)
        except OSError:
            return None

    def _quarantine(self, path: Path, kind: str, key: str, why: str) -> Path | None:
        """Move a damaged entry to <root>/.quarantine/ with one warning line."""
        if not os.path.lexists(path):  # another process moved it meanwhile
            return None
        try:
            dest = self._aside(path, f"{kind}-{key}")
        except FileNotFoundError:
            return None
        except OSError as e:  # a read-only store: left in place, never served; the healthy entries still are
            _warn(f"{path}: {why}; cannot be moved aside ({one_line(e)}), not served")
            return None
        _warn(f"{path}: {why}; moved to {dest}, not served (a sweep computes it again)")
        return dest

    def put(self, kind: str, config: Any, metrics: Mapping[str, Any], meta: Mapping | None = None) -> Result:
        """Write one run atomically; if an intact one is already stored, keep it and return it."""
        config = resolve_config(kind, config)
        key = config_hash(kind, config)
        arrays = _checked_arrays(kind, key, metrics)
        full_meta = {"kind": kind, "key": key, "seed": getattr(config, "seed", None),
                     **environment_meta(), "pid": os.getpid(), **dict(meta or {})}
        final = self.root / kind / key
        if os.path.lexists(final) and (r := self._load(final, kind, key, expected=config)) is not None:
            return r
        try:
            with atomic_path(final, TMP_PREFIX.strip(".-")) as tmp:
                _write_entry(tmp, {"kind": kind, "config": to_dict(config)}, arrays, full_meta)
        except OSError:
            if not final.is_dir():  # not a lost race with another writer: a real error
                raise
        r = self._load(final, kind, key, expected=config)
        if r is None:
            raise StoreError(f"{final}: written but does not verify")
        return r

    def _entries(self, kind: str | None = None, strays: list[Path] | None = None) -> Iterator[tuple[str, Path]]:
        """(kind, path) of every entry; names that are not run keys go to ``strays`` (never read, never moved)."""
        kinds = [kind] if kind else [p.name for p in _children(self.root) if p.is_dir()]
        for k in kinds:
            for p in _children(self.root / k):
                if _KEY.fullmatch(p.name):
                    yield k, p
                elif strays is not None:
                    strays.append(p)

    def results(self, kind: str | None = None) -> Iterator[Result]:
        """Every complete, intact run in the store (of one kind, or all)."""
        for k, p in self._entries(kind):
            r = self._load(p, k, p.name)
            if r is not None:
                yield r

    def check(self, repair: bool = False, min_age_s: float = STALE_TEMP_S,
              derived: Callable[[Path, dict], list[tuple[Path, str]]] | None = None) -> CheckReport:
        """Verify every file of every entry (derived copies such as digest.npz included; ``derived(path, meta)``
        names more problems of them) and remove stale temp dirs; ``repair`` moves damaged entries aside and removes
        damaged derived copies. study.pipeline.scheduling's check_store adds everything under .partial/."""
        report = CheckReport(temp_removed=self.clean_temp(min_age_s), repaired=repair)
        for link in (p for p in _children(self.root / LOCKS, hidden=True) if p.is_symlink()):
            report.damaged.append((link, "a symbolic link, never followed (the run's lock cannot be taken)"))
            if repair and self._move_aside(link, f"lock-{link.name}") is not None:
                report.quarantined.append(link)
        for k, p in self._entries(strays=report.ignored):
            try:
                _, meta = verify_entry(p, k, p.name, full=True)
            except (Damaged, OSError) as e:
                report.damaged.append((p, str(e) if isinstance(e, Damaged) else one_line(e)))
                with contextlib.redirect_stderr(io.StringIO()):
                    if repair and self._quarantine(p, k, p.name, str(e)) is not None:
                        report.quarantined.append(p)
                continue
            problems = derived_problems(p, meta)
            problems += derived(p, meta) if derived is not None and not problems else []
            report.intact += not problems
            for file, why in problems:
                report.damaged.append((file, why))
                if repair:
                    with contextlib.suppress(OSError):
                        file.unlink()
                        report.rewritten.append(file)
        return report

    def lock(self, kind: str, key: str) -> contextlib.AbstractContextManager:
        """Hold the lock of one run key (<root>/.locks/<kind>-<key>.lock) for a with block; blocks."""
        return _flock(self.root / LOCKS / f"{kind}-{key}.lock")

    def temp_dirs(self, kind: str | None = None) -> list[Path]:
        """Temp dirs of writes in progress or of writers that died (never read as results)."""
        parents = [self.root / kind] if kind else [p for p in _children(self.root) if p.is_dir()]
        return sorted(p for d in parents for p in _children(d, hidden=True)
                      if p.is_dir() and p.name.startswith(TMP_PREFIX))

    def clean_temp(self, min_age_s: float = STALE_TEMP_S, kind: str | None = None) -> list[Path]:
        """Remove temp dirs untouched for ``min_age_s`` seconds (a live write takes a second or two)."""
        now, removed = time.time(), []
        for p in self.temp_dirs(kind):
            try:
                newest = max([p.stat().st_mtime] + [c.stat().st_mtime for c in p.iterdir()])
            except FileNotFoundError:  # finished or removed meanwhile
                continue
            if now - newest >= min_age_s:
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p)
        return removed


def _checked_arrays(kind: str, key: str, metrics: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The metrics as named numeric arrays, with every array the kind requires (else StoreError)."""
    arrays = {}
    for name, value in metrics.items():
        arr = np.asarray(value)
        if arr.dtype == object:
            raise StoreError(f"metric {name!r} of {kind}/{key} is not a numeric array")
        arrays[str(name)] = arr
    try:
        _check_arrays(kind, list(arrays))
    except Damaged as e:
        raise StoreError(f"{kind}/{key}: {e}") from None
    return arrays


def _write_entry(folder: Path, stored_config: dict, arrays: dict[str, np.ndarray], meta: dict) -> None:
    """Fill a new entry folder: metrics.npz, then config.json and meta.json (with the metrics file's record)."""
    folder.mkdir()
    with open(folder / METRICS_FILE, "wb") as f:
        np.savez(f, **arrays)
    write_plain_json(folder / CONFIG_FILE, stored_config)
    write_plain_json(folder / META_FILE, {**meta, "metrics_file": metrics_record(folder / METRICS_FILE)})


@contextlib.contextmanager
def _flock(path: Path) -> Iterator[None]:
    """An exclusive fcntl.flock on path for the with block (released when its file closes)."""
    if fcntl is None:  # no flock on this platform: concurrent sweeps may compute a run twice
        yield
        return
    try:
        no_symlink(path.parent)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as e:
        why = "a symbolic link, never followed" if e.errno == errno.ELOOP else one_line(e)
        raise StoreError(f"{e.filename or path}: {why}; the run's lock cannot be taken") from None
    try:
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:  # another process computes this run: say who, then wait for it
                _warn(f"{path.stem}: {_holder(fd)}; waiting for it to finish")
                fcntl.flock(fd, fcntl.LOCK_EX)
            with contextlib.suppress(OSError):  # who holds it, for the next process that waits
                os.ftruncate(fd, 0)
                os.pwrite(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                          "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}).encode(), 0)
        except OSError as e:  # a shared filesystem without locks: go on unlocked rather than fail the run
            if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                raise
        yield
    finally:
        os.close(fd)


def _holder(fd: int) -> str:
    """Who holds a lock, from what its holder wrote into the lock file."""
    try:
        info = json.loads(os.pread(fd, 4096, 0) or b"{}")
        return f"locked by pid {info['pid']} on {info['host']} since {info['since']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "locked by another process"


def _children(folder: Path, hidden: bool = False) -> list[Path]:
    """Sorted entries of a folder (none if it is missing); dot-names only with ``hidden``."""
    try:
        return sorted(p for p in folder.iterdir() if hidden or not p.name.startswith("."))
    except OSError:  # missing, not a folder, or not ours to list: nothing stored there
        return []


def write_plain_json(path: Path, obj: Any) -> None:
    """JSON into a file inside a temp dir (the dir itself is renamed atomically)."""
    path.write_text(json.dumps(obj, indent=2, sort_keys=True, default=str, allow_nan=False) + "\n")
