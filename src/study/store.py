"""Results store: one directory per run, keyed by a hash of its kind and resolved config.

Layout: ``<root>/<kind>/<hash>/`` with ``config.json`` (kind and resolved
config), ``meta.json`` (seed, package versions, git commit, host, times) and
``metrics.npz``. A run is written into ``<root>/<kind>/.tmp-<hash>-<pid>-<rand>``
and renamed into place, so a run is complete iff its final directory exists; a
process killed while writing leaves only a temp dir, which is never read.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import json
import os
import platform
import secrets
import shutil
import socket
import subprocess
import time
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from .config import ConfigError, from_dict, to_dict

HASH_CHARS = 16
TMP_PREFIX = ".tmp-"
CONFIG_FILE, META_FILE, METRICS_FILE = "config.json", "meta.json", "metrics.npz"


class StoreError(RuntimeError):
    """The store holds something inconsistent with what was asked for."""


def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no whitespace): the text that is hashed."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def resolve_config(kind: str, config: Any) -> Any:
    """The typed config of ``kind``: dicts go through from_dict, dataclasses are re-normalised.

    Re-normalising makes ``Cfg(lr=1)`` and ``Cfg(lr=1.0)`` the same run.
    """
    if isinstance(config, Mapping):
        from .runs import config_class

        return from_dict(config_class(kind), dict(config))
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return from_dict(type(config), to_dict(config))
    raise ConfigError(f"config of kind {kind!r}: expected a mapping or a config dataclass, got {config!r}")


def config_hash(kind: str, config: Any) -> str:
    """First 16 hex chars of sha256 over the canonical JSON of {kind, resolved config}."""
    plain = to_dict(resolve_config(kind, config))
    text = canonical_json({"kind": kind, "config": plain})
    return hashlib.sha256(text.encode()).hexdigest()[:HASH_CHARS]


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
            "host": socket.gethostname(), "platform": platform.platform()}


def _write_json(path: Path, obj: Any) -> None:
    with open(path, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True, default=str)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())


class Result:
    """One completed run: its config, meta and metrics (metrics load on first access)."""

    def __init__(self, kind: str, key: str, path: Path, config: Any, meta: dict,
                 cached: bool = True, spec: Any = None):
        self.kind, self.key, self.path = kind, key, Path(path)
        self.config = config  # typed config (a plain dict if the kind is not registered here)
        self.meta = meta
        self.cached = cached  # True: loaded from the store; False: computed by this call
        self.spec = spec  # the RunSpec it answers, when it came from run_sweep
        self._metrics: dict[str, np.ndarray] | None = None

    @property
    def metrics(self) -> dict[str, np.ndarray]:
        if self._metrics is None:
            with np.load(self.path / METRICS_FILE, allow_pickle=False) as z:
                self._metrics = {k: z[k] for k in z.files}
        return self._metrics

    def __getitem__(self, name: str) -> np.ndarray:
        return self.metrics[name]

    def __repr__(self) -> str:
        state = "cached" if self.cached else "computed"
        return f"Result({self.kind}/{self.key}, {state})"


class Store:
    """A directory of completed runs, ``<root>/<kind>/<hash>``; safe for concurrent writers."""

    def __init__(self, root: str | os.PathLike = "results"):
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"Store({str(self.root)!r})"

    def key(self, kind: str, config: Any) -> str:
        return config_hash(kind, config)

    def path(self, kind: str, config: Any) -> Path:
        return self.root / kind / self.key(kind, config)

    def contains(self, kind: str, config: Any) -> bool:
        return self.path(kind, config).is_dir()

    def get(self, kind: str, config: Any) -> Result | None:
        """The stored result of this run, or None; reads only config.json and meta.json."""
        config = resolve_config(kind, config)
        key = config_hash(kind, config)
        path = self.root / kind / key
        if not path.is_dir():
            return None
        return self._load(path, kind, key, expected=config)

    def _load(self, path: Path, kind: str, key: str, expected: Any = None) -> Result:
        with open(path / CONFIG_FILE) as f:
            stored = json.load(f)
        if expected is not None:
            want = {"kind": kind, "config": to_dict(expected)}
            if canonical_json(stored) != canonical_json(want):
                raise StoreError(f"{path}: config.json does not match the requested config (hash collision?)")
            config = expected
        else:
            config = stored["config"]
            try:
                from .runs import config_class

                config = from_dict(config_class(kind), config)
            except Exception:  # kind not importable here: keep the plain dict
                pass
        with open(path / META_FILE) as f:
            meta = json.load(f)
        return Result(kind, key, path, config, meta, cached=True)

    def put(self, kind: str, config: Any, metrics: Mapping[str, Any], meta: Mapping | None = None) -> Result:
        """Write one run atomically; if it is already complete, keep the stored one and return it."""
        config = resolve_config(kind, config)
        key = config_hash(kind, config)
        arrays = {}
        for name, value in metrics.items():
            arr = np.asarray(value)
            if arr.dtype == object:
                raise StoreError(f"metric {name!r} of {kind}/{key} is not a numeric array")
            arrays[str(name)] = arr
        full_meta = {"kind": kind, "key": key, "seed": getattr(config, "seed", None),
                     **environment_meta(), "pid": os.getpid(), **dict(meta or {})}
        parent = self.root / kind
        parent.mkdir(parents=True, exist_ok=True)
        final = parent / key
        if final.is_dir():
            return self._load(final, kind, key, expected=config)
        tmp = parent / f"{TMP_PREFIX}{key}-{os.getpid()}-{secrets.token_hex(4)}"
        tmp.mkdir()
        try:
            _write_json(tmp / CONFIG_FILE, {"kind": kind, "config": to_dict(config)})
            _write_json(tmp / META_FILE, full_meta)
            with open(tmp / METRICS_FILE, "wb") as f:
                np.savez(f, **arrays)
                f.flush()
                os.fsync(f.fileno())
            try:
                os.rename(tmp, final)
            except OSError:
                if not final.is_dir():  # not a lost race with another writer: a real error
                    raise
                shutil.rmtree(tmp, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return self._load(final, kind, key, expected=config)

    def results(self, kind: str | None = None) -> Iterator[Result]:
        """Every complete run in the store (of one kind, or all)."""
        if kind:
            kinds = [kind]
        else:
            kinds = sorted(p.name for p in self.root.iterdir() if p.is_dir()) if self.root.is_dir() else []
        for k in kinds:
            d = self.root / k
            if not d.is_dir():
                continue
            for p in sorted(d.iterdir()):
                if p.is_dir() and not p.name.startswith("."):
                    yield self._load(p, k, p.name)

    def temp_dirs(self, kind: str | None = None) -> list[Path]:
        """Temp dirs of writes in progress or of writers that died (never read as results)."""
        if not self.root.is_dir():
            return []
        parents = [self.root / kind] if kind else [p for p in self.root.iterdir() if p.is_dir()]
        return sorted(p for d in parents if d.is_dir() for p in d.iterdir()
                      if p.is_dir() and p.name.startswith(TMP_PREFIX))

    def clean_temp(self, min_age_s: float = 600.0, kind: str | None = None) -> list[Path]:
        """Remove temp dirs untouched for ``min_age_s`` seconds (a live write takes far less)."""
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
