"""One finished run, wherever it is read from: a results store's entry or an exported digest.

A :class:`Result` carries the run's kind, store key, config and meta; its metrics are read on first
access by the reader its source gives (:mod:`study.records.store` or :mod:`study.records.digest`). Which source a
results folder is, :func:`study.records.digest.open_results` decides, once.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

Arrays = dict[str, np.ndarray]


class Result:
    """One completed run: its config, meta and metrics (read on first access).

    ``spec`` is the sweep entry the run answers, where one asked for it: its group and axis tags
    label the figures (study.figures.plots)."""

    def __init__(self, kind: str, key: str, path: Path, config: Any, meta: dict, read: Callable[[], Arrays],
                 cached: bool = True, spec: Any = None):
        self.kind, self.key, self.path = kind, key, Path(path)
        self.config = config  # typed config (a plain dict if the kind is not registered here)
        self.meta = meta
        self.cached = cached  # True: loaded from the store or a digest; False: computed by this call
        self.spec = spec
        self._read, self._metrics = read, None

    def answering(self, spec: Any) -> Result:
        """This result as the answer to the sweep entry ``spec`` (its config, group and tags)."""
        out = Result(self.kind, self.key, self.path, spec.config, self.meta, self._read, self.cached, spec)
        out._metrics = self._metrics
        return out

    @property
    def metrics(self) -> Arrays:
        if self._metrics is None:
            self._metrics = self._read()
        return self._metrics

    @property
    def group(self) -> str:
        return self.spec.group

    @property
    def tags(self) -> dict:
        return self.spec.tags

    def __getitem__(self, name: str) -> np.ndarray:
        return self.metrics[name]

    def __repr__(self) -> str:
        return f"Result({self.kind}/{self.key}, {'cached' if self.cached else 'computed'})"
