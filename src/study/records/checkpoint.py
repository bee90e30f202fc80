"""Checkpoints within a run, so that a long run killed midway resumes where it was.

While the executor runs a task it sets the run's :class:`Checkpoint` (see :func:`running`); the
DQN trainer then resumes from it and saves after ``FIRST_S`` (60 s), then every ``interval_s`` seconds
of wall time (a short run never writes one). A DQN checkpoint holds everything a tick reads: parameters,
target, optimiser state, replay buffers, every random stream, the environments and the metrics so far, so a resumed
run ends with the same metrics as an uninterrupted one. Kinds that loop over independent items
(supervised: each (family, n); barren plateau: each chunk of agents) save the items done so far
with :meth:`Checkpoint.tick_state`. A checkpoint lives inside the results store at
``<root>/.partial/<kind>-<hash>/checkpoint.pt`` (a dot folder, never read as a result), is written
atomically (:mod:`study.base.fileio`), and is removed once the run has finished. Next to it,
``config.json`` records the run's kind and config, so that ``study store check`` can verify a checkpoint
against its run without the sweep.

A checkpoint holds data only (tensors, numbers, strings and their containers) and names its run (kind and
key); it is read with ``torch.load(weights_only=True)``, never unpickled, and never through a symbolic link
(docs/store.md#what-the-store-guarantees). A checkpoint is an optimisation: one that cannot be read, names
another run, or does not fit its run (other agents, other shapes), is moved to ``<root>/.quarantine/`` with
one warning naming the file, and the run starts again from its beginning, its last good state; a save that
fails (a full disk) warns once and training goes on.
"""
from __future__ import annotations

import contextlib
import contextvars
import os
import random
import secrets
import shutil
import sys
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import torch

from ..base.config import env_seconds, to_dict
from ..base.errors import one_line
from ..base.fileio import atomic_path, no_symlink, write_json
from .identity import config_hash

PARTIAL_DIR, CHECKPOINT_FILE, CONFIG_FILE = ".partial", "checkpoint.pt", "config.json"
INTERVAL_ENV, DEFAULT_INTERVAL_S = "STUDY_CHECKPOINT_SECONDS", 180.0
FIRST_S = 60.0  # the first save comes within a minute, so that an interrupt early in a run loses at most that


def interval_seconds() -> float:
    """Seconds between checkpoint saves: STUDY_CHECKPOINT_SECONDS, else DEFAULT_INTERVAL_S (checked before compute
    by run_sweep, so a bad value is one line)."""
    return env_seconds(INTERVAL_ENV, DEFAULT_INTERVAL_S, "how often a long run saves its checkpoint")

_CURRENT: contextvars.ContextVar[Checkpoint | None] = contextvars.ContextVar("study_checkpoint", default=None)


def path_for(root: str | os.PathLike, kind: str, config: Any) -> Path:
    """Where the checkpoint of run (kind, config) lives in the store at ``root``."""
    return Path(root) / PARTIAL_DIR / f"{kind}-{config_hash(kind, config)}" / CHECKPOINT_FILE


def folder_run(folder: Path) -> dict | None:
    """The run {kind, key} a folder ``<root>/.partial/<kind>-<key>/`` is named after (None elsewhere): the identity
    every file in it must carry."""
    if folder.parent.name != PARTIAL_DIR:
        return None
    kind, _, key = folder.name.rpartition("-")
    return {"kind": kind, "key": key}


def warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr, flush=True)


def quarantine(path: str | os.PathLike, why: str, quiet: bool = False) -> Path | None:
    """Move a damaged file of ``<root>/.partial/`` to ``<root>/.quarantine/`` with one warning naming it.

    Where it cannot be moved (a read-only store) it is left in place, never read, and the warning says so."""
    path = Path(path)
    partial = next((p for p in path.parents if p.name == PARTIAL_DIR), None)
    root = partial.parent if partial is not None else path.parent
    name = "-".join(path.relative_to(partial).parts) if partial is not None else path.name
    dest = root / ".quarantine" / f"partial-{name}-{time.strftime('%Y%m%dT%H%M%S')}-{secrets.token_hex(2)}"
    try:
        no_symlink(dest.parent)
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.rename(path, dest)
    except FileNotFoundError:  # another process moved it meanwhile
        return None
    except OSError as e:
        if not quiet:
            warn(f"{path}: {why}; cannot be moved aside ({one_line(e)}), not used")
        return None
    if not quiet:
        warn(f"{path}: {why}; moved to {dest}, the run starts again from its last good state")
    return dest


_ARRAY, _SET = "__ndarray__", "__set__"  # how to_plain marks a numpy array (as a tensor) and a set (as a list)


def to_plain(obj: Any) -> Any:
    """``obj`` as what torch.load(weights_only=True) reads back: numpy arrays as marked tensors, numpy numbers as
    Python ones, sets as marked lists (:func:`from_plain` undoes it)."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return {_ARRAY: torch.from_numpy(obj.copy())}
    if isinstance(obj, (set, frozenset)):
        return {_SET: [to_plain(v) for v in sorted(obj)]}
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_plain(v) for v in obj)
    return obj


def from_plain(obj: Any) -> Any:
    """The objects :func:`to_plain` was given."""
    if isinstance(obj, dict) and set(obj) == {_ARRAY}:
        return obj[_ARRAY].numpy()
    if isinstance(obj, dict) and set(obj) == {_SET}:
        return {from_plain(v) for v in obj[_SET]}
    if isinstance(obj, dict):
        return {k: from_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(from_plain(v) for v in obj)
    return obj


def run_name(run: Any) -> str:
    """``kind-key`` of a run record {kind, key}, or what the record is."""
    return f"{run['kind']}-{run['key']}" if isinstance(run, dict) and {"kind", "key"} <= set(run) else repr(run)[:80]


def symlink_in(path: Path) -> Path | None:
    """The checkpoint's folder or file where it is a symbolic link (never followed), else None."""
    return next((p for p in (path.parent, path) if p.is_symlink()), None)


def read_file(path: Path, run: dict | None = None) -> Any:
    """The state saved in a checkpoint file, read as data only (torch.load with weights_only=True, never through a
    symbolic link; docs/store.md#what-the-store-guarantees); ValueError unless it names ``run`` ({kind, key})."""
    link = symlink_in(path)
    if link is not None:
        raise ValueError(f"{link.name} is a symbolic link (never followed)")
    with os.fdopen(os.open(path, os.O_RDONLY | os.O_NOFOLLOW), "rb") as f, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch's notes on a garbled file: the caller names it in one line
        blob = torch.load(f, map_location="cpu", weights_only=True)
    if not isinstance(blob, dict) or set(blob) != {"run", "state"}:
        raise ValueError("not a checkpoint of this package's format")
    if run is not None and blob["run"] != run:
        raise ValueError(f"checkpoint of run {run_name(blob['run'])}, not of {run_name(run)}")
    return from_plain(blob["state"])


def write_file(path: Path, run: dict | None, state: Any) -> None:
    """Save ``state`` as a checkpoint of ``run`` that :func:`read_file` reads back."""
    torch.save({"run": run, "state": to_plain(state)}, path)


STACK_KEYS = ("format", "agents", "seconds", "online", "target", "opt_steps", "opt_state", "replay", "rngs", "envs",
              "state", "torch_rng", "numpy_rng", "python_rng")


def check_stack_blob(blob: Any, agents: list, episodes: int, like: dict | None = None) -> None:
    """Raise ValueError unless ``blob`` is the checkpoint of a stack (``Stack.checkpoint_state``) of ``agents``
    ((seed, k) pairs) playing ``episodes`` episodes; ``like`` (a fresh stack's parameters) also fixes every
    parameter's shape."""
    if not isinstance(blob, dict) or set(STACK_KEYS) - set(blob):
        raise ValueError("not a checkpoint of a DQN stack")
    got = [tuple(a) for a in blob["agents"]]
    if got != [tuple(a) for a in agents]:
        raise ValueError(f"checkpoint of the agents {got[:4]}, the run has {list(agents)[:4]} "
                         f"({len(got)} and {len(agents)} agents)")
    A = len(agents)
    for name in ("online", "target"):
        for k, v in blob[name].items():
            if v.shape[0] != A or (like is not None and (k not in like or v.shape != like[k].shape)):
                raise ValueError(f"{name} parameter {k} has shape {tuple(v.shape)}, the run needs "
                                 f"{tuple(like[k].shape) if like is not None and k in like else (A, '...')}")
        if like is not None and set(blob[name]) != set(like):
            raise ValueError(f"{name} parameters {sorted(blob[name])}, the run has {sorted(like)}")
    for k, v in blob["replay"].items():
        if getattr(v, "shape", (A,))[0] != A:
            raise ValueError(f"replay buffer {k} has {v.shape[0]} rows, the run has {A} agents")
    returns = blob["state"].get("returns") if isinstance(blob["state"], dict) else None
    if len(blob["rngs"]) != A or len(blob["envs"]) != A or getattr(returns, "shape", None) != (A, episodes):
        raise ValueError(f"environments, streams or returns do not fit {A} agents of {episodes} episodes")


def check_item_state(state: Any, qubits: tuple, items: set, shape: Any) -> None:
    """Raise ValueError unless ``state`` is the (metrics so far, items done) of an item loop over ``qubits``:
    ``shape(key)`` is each array's shape, ``items`` the items the run has."""
    if not (isinstance(state, tuple) and len(state) == 2 and isinstance(state[0], dict) and isinstance(state[1], set)):
        raise ValueError("not the (metrics, items done) of an item loop")
    out, finished = state
    if list(np.asarray(out.get("qubits", [])).tolist()) != list(qubits):
        raise ValueError(f"qubits {out.get('qubits')!r}, the run has {list(qubits)}")
    if finished - items:
        raise ValueError(f"items {sorted(finished - items)[:3]} are not items of the run")
    for k, v in out.items():
        if k != "qubits" and np.shape(v) != shape(k):
            raise ValueError(f"array {k} has shape {np.shape(v)}, the run needs {shape(k)}")


def _streams() -> dict:
    """The process-wide random streams a run draws from besides its own (torch, numpy, python)."""
    return {"torch_rng": torch.get_rng_state(), "numpy_rng": np.random.get_state(), "python_rng": random.getstate()}


def _set_streams(blob: dict) -> None:
    torch.set_rng_state(blob["torch_rng"])
    np.random.set_state(tuple(blob["numpy_rng"]))
    python = blob["python_rng"]
    random.setstate((python[0], tuple(python[1]), python[2]))


class Checkpoint:
    """Saves a stack (:class:`study.trainers.dqn.Stack`: its ``checkpoint_state`` and ``restore``) every
    ``interval_s`` seconds to ``path`` (atomically) and resumes from it.

    ``record`` (the run's kind and config) is written next to the first save as config.json, and every save
    names the run (kind and key), so that a checkpoint of another run is never resumed."""

    def __init__(self, path: str | os.PathLike, interval_s: float | None = None, record: dict | None = None):
        self.path, self.record = Path(path), record
        self.run = folder_run(self.path.parent)
        self.interval_s = interval_seconds() if interval_s is None else float(interval_s)
        # an interval the caller names holds from the start; the default's first save comes after FIRST_S
        self.first_s = min(FIRST_S, self.interval_s) if interval_s is None else self.interval_s
        self.last, self.saves, self.save_seconds = time.monotonic(), 0, 0.0
        self.failed = False  # a save failed (warned once); later ones are still tried
        self.resumed = False  # this run went on from a checkpoint that fitted it

    def _read(self, check: Callable[[Any], None]) -> Any | None:
        """The saved state where there is one that names this run and passes ``check``; one that does not (or a
        symbolic link) is moved aside, and the run starts again (a checkpoint is an optimisation)."""
        self.last = time.monotonic()
        link = symlink_in(self.path)
        if link is None and not self.path.is_file():
            return None
        try:
            state = read_file(self.path, self.run)
            check(state)
        except Exception as e:
            quarantine(link or self.path, f"cannot be resumed ({one_line(e)})")
            return None
        self.resumed = True
        return state

    def resume(self, stack) -> bool:
        """Load the checkpoint into ``stack`` if there is one that fits it; True if it did."""
        blob = self._read(lambda b: check_stack_blob(b, stack.settings.agents, stack.hp.episodes, like=stack.online))
        if blob is None:
            return False
        stack.restore(blob)
        _set_streams(blob)
        return True

    def _write(self, state: Any) -> None:
        """One atomic save; a failure (a full disk, a symbolic link) warns once and the run goes on without it."""
        t0 = time.perf_counter()
        try:
            no_symlink(self.path.parent, self.path)
            if self.record is not None and not (self.path.parent / CONFIG_FILE).is_file():
                write_json(self.path.parent / CONFIG_FILE, self.record, sort_keys=True)
            with atomic_path(self.path) as tmp:
                write_file(tmp, self.run, state)
        except Exception as e:
            if not self.failed:
                warn(f"{self.path}: checkpoint not saved ({one_line(e)}); the run goes on without it")
            self.failed = True
        else:
            self.saves += 1
        self.save_seconds += time.perf_counter() - t0
        self.last = time.monotonic()

    def tick(self, stack) -> None:
        """Save if the interval has passed since the last save (the first: ``first_s`` since the start)."""
        if time.monotonic() - self.last >= self._due():
            self.save(stack)

    def _due(self) -> float:
        return self.interval_s if self.saves else min(self.first_s, self.interval_s)

    def save(self, stack) -> None:
        self._write({**stack.checkpoint_state(), **_streams()})

    def load_state(self, check: Callable[[Any], None] | None = None) -> Any | None:
        """The (metrics, items done) of the last :meth:`tick_state` of this run (kinds that loop over items), or
        None; ``check(state)`` raises ValueError where it does not fit the run (it is then moved aside)."""
        return self._read(check or (lambda state: None))

    def tick_state(self, state: Any) -> None:
        """Save ``state`` (metrics of the items done so far: arrays, numbers, sets) if the interval has passed."""
        if time.monotonic() - self.last >= self._due():
            self._write(state)

    def remove(self) -> None:
        """Drop the checkpoint (its run is complete); a symbolic link is removed, never followed, and a folder that
        cannot be removed is named."""
        folder = self.path.parent
        try:
            if folder.is_symlink():
                folder.unlink()
            elif folder.exists():
                shutil.rmtree(folder)
        except OSError as e:
            warn(f"{folder}: cannot be removed ({one_line(e)}); `python -m study store check --repair` moves it aside")


def current() -> Checkpoint | None:
    """The checkpoint of the run this process is executing, if the executor set one."""
    return _CURRENT.get()


@contextlib.contextmanager
def running(root: str | os.PathLike, kind: str, config: Any,
            interval_s: float | None = None) -> Iterator[Checkpoint]:
    """Make the checkpoint of run (kind, config) current; remove it when the block ends without error."""
    ck = Checkpoint(path_for(root, kind, config), interval_s, {"kind": kind, "config": to_dict(config)})
    token = _CURRENT.set(ck)
    try:
        yield ck
    finally:
        _CURRENT.reset(token)
    ck.remove()


def checkpointed(root: str | os.PathLike, kind: str, config: Any, execute: Callable,
                 progress: Any = None) -> tuple[Any, bool]:
    """(``execute(config, progress)``, whether it resumed from a checkpoint) with the run's checkpoint current
    (what the executor calls)."""
    with running(root, kind, config) as ck:
        out = execute(config, progress)
    return out, ck.resumed
