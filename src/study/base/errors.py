"""Errors a user can cause, and their one-line descriptions (CLI, executors and reproduce share them)."""
from __future__ import annotations

import re

from .config import ConfigError


class DivergedError(RuntimeError):
    """A run's loss or parameters became non-finite; it stops instead of storing a NaN result."""

    def __init__(self, step: int, what: str, agent: int | None = None):
        self.step, self.what, self.agent = step, what, agent  # agent: its row in the stack, where one diverged
        super().__init__(f"diverged at step {step}: {what} (lower the learning rates or check the config)")

    def __reduce__(self):  # rebuilt from (step, what, agent) when it crosses a process boundary
        return type(self), (self.step, self.what, self.agent)


class RunsFailed(RuntimeError):
    """Some runs of one task failed (members of a pack), each with its label and one-line reason; the task's
    other runs are stored."""

    def __init__(self, failures: list[tuple[str, str]]):
        self.failures = list(failures)
        super().__init__("; ".join(f"{label}: {why}" for label, why in self.failures))

    def __reduce__(self):
        return type(self), (self.failures,)


def one_line(e: BaseException) -> str:
    """``Type: message`` on one line; OSError with its file, a failed notebook with its cell."""
    nb = notebook_failure(e)
    if nb:
        return nb
    if isinstance(e, OSError) and e.strerror:
        where = f": {e.filename}" if e.filename else ""
        text = f"{e.strerror}{where}"
    elif isinstance(e, MemoryError):
        text = f"out of memory{': ' + str(e) if str(e) else ''}"
    else:
        text = str(e) or repr(e)
    text = " ".join(text.split())
    if isinstance(e, (ConfigError, DivergedError, RunsFailed)) or type(e).__name__ in ("StoreError", "SweepRunError"):
        return text
    return f"{type(e).__name__}: {text}"


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def notebook_failure(e: BaseException, notebook: str | None = None) -> str | None:
    """``notebook cell N: Type: message`` for a papermill cell error, else None."""
    if type(e).__name__ != "PapermillExecutionError":
        return None
    cause = _ANSI.sub("", f"{e.ename}: {e.evalue}")
    cause = " ".join(cause.split())
    name = f"{notebook} " if notebook else ""
    return f"{name}cell {e.exec_count if e.exec_count is not None else e.cell_index}: {cause}"
