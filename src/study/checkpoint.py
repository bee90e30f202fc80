"""Checkpoints within a run, so that a long run killed midway resumes where it was.

While the executor runs a task it sets the run's :class:`Checkpoint` (see :func:`running`); the
DQN trainer then resumes from it and saves every ``interval_s`` seconds of wall time (a short run
never writes one). A DQN checkpoint holds everything a tick reads: parameters, target, optimiser
state, replay buffers, every random stream, the environments and the metrics so far, so a resumed
run ends with the same metrics as an uninterrupted one. Kinds that loop over independent items
(supervised: each (family, n); barren plateau: each chunk of agents) save the items done so far
with :meth:`Checkpoint.tick_state`. A checkpoint lives inside the results store at
``<root>/.partial/<kind>-<hash>/checkpoint.pt`` (a dot folder, never read as a result), is written
atomically (:mod:`study.fileio`), and is removed once the run has finished.
"""
from __future__ import annotations

import contextlib
import contextvars
import os
import pickle
import random
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import torch

from .config import env_seconds
from .fileio import atomic_path
from .identity import config_hash

PARTIAL_DIR, CHECKPOINT_FILE = ".partial", "checkpoint.pt"
INTERVAL_ENV, DEFAULT_INTERVAL_S = "STUDY_CHECKPOINT_SECONDS", 180.0

def interval_seconds() -> float:
    """Seconds between checkpoint saves: STUDY_CHECKPOINT_SECONDS, else DEFAULT_INTERVAL_S (checked before compute
    by run_sweep, so a bad value is one line)."""
    return env_seconds(INTERVAL_ENV, DEFAULT_INTERVAL_S, "how often a long run saves its checkpoint")


_CURRENT: contextvars.ContextVar[Checkpoint | None] = contextvars.ContextVar("study_checkpoint", default=None)


def path_for(root: str | os.PathLike, kind: str, config: Any) -> Path:
    """Where the checkpoint of run (kind, config) lives in the store at ``root``."""
    return Path(root) / PARTIAL_DIR / f"{kind}-{config_hash(kind, config)}" / CHECKPOINT_FILE


def _streams() -> dict:
    """The process-wide random streams a run draws from besides its own (torch, numpy, python)."""
    return {"torch_rng": torch.get_rng_state(), "numpy_rng": np.random.get_state(), "python_rng": random.getstate()}


def _set_streams(blob: dict) -> None:
    torch.set_rng_state(blob["torch_rng"])
    np.random.set_state(blob["numpy_rng"])
    random.setstate(blob["python_rng"])


class Checkpoint:
    """Saves a stack (:class:`study.trainers.dqn.Stack`: its ``checkpoint_state`` and ``restore``) every ``interval_s``
    seconds to ``path`` (atomically) and resumes from it."""

    def __init__(self, path: str | os.PathLike, interval_s: float | None = None):
        self.path = Path(path)
        self.interval_s = interval_seconds() if interval_s is None else float(interval_s)
        self.last, self.saves, self.save_seconds = time.monotonic(), 0, 0.0

    def resume(self, stack) -> bool:
        """Load the checkpoint into ``stack`` if there is one; True if it did."""
        self.last = time.monotonic()
        if not self.path.is_file():
            return False
        blob = torch.load(self.path, map_location="cpu", weights_only=False)
        stack.restore(blob)
        _set_streams(blob)
        return True

    def tick(self, stack) -> None:
        """Save if the interval has passed since the last save (or the start)."""
        if time.monotonic() - self.last >= self.interval_s:
            self.save(stack)

    def save(self, stack) -> None:
        t0 = time.perf_counter()
        with atomic_path(self.path) as tmp:
            torch.save({**stack.checkpoint_state(), **_streams()}, tmp)
        self.saves += 1
        self.save_seconds += time.perf_counter() - t0
        self.last = time.monotonic()

    def load_state(self) -> Any | None:
        """The object of the last :meth:`tick_state` of this run (kinds that loop over items), or None."""
        self.last = time.monotonic()
        if not self.path.is_file():
            return None
        with open(self.path, "rb") as f:
            return pickle.load(f)

    def tick_state(self, state: Any) -> None:
        """Save a picklable ``state`` (metrics of the items done so far) if the interval has passed."""
        if time.monotonic() - self.last < self.interval_s:
            return
        t0 = time.perf_counter()
        with atomic_path(self.path) as tmp, open(tmp, "wb") as f:
            pickle.dump(state, f, protocol=pickle.HIGHEST_PROTOCOL)
        self.saves += 1
        self.save_seconds += time.perf_counter() - t0
        self.last = time.monotonic()

    def remove(self) -> None:
        """Drop the checkpoint (its run is complete)."""
        shutil.rmtree(self.path.parent, ignore_errors=True)


def current() -> Checkpoint | None:
    """The checkpoint of the run this process is executing, if the executor set one."""
    return _CURRENT.get()


@contextlib.contextmanager
def running(root: str | os.PathLike, kind: str, config: Any,
            interval_s: float | None = None) -> Iterator[Checkpoint]:
    """Make the checkpoint of run (kind, config) current; remove it when the block ends without error."""
    ck = Checkpoint(path_for(root, kind, config), interval_s)
    token = _CURRENT.set(ck)
    try:
        yield ck
    finally:
        _CURRENT.reset(token)
    ck.remove()


def run(root: str | os.PathLike, kind: str, config: Any, execute: Callable, progress: Any = None) -> Any:
    """``execute(config, progress)`` with the run's checkpoint current (what the executor calls)."""
    with running(root, kind, config):
        return execute(config, progress)
