"""What a sweep expands to: one :class:`RunSpec` per run (kind, panel, axis tags, typed config), the :class:`Sweep`
that holds them in file order, ``--only`` selections over their axes, and the command line that repeats a sweep.
"""
from __future__ import annotations

import os
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from .overrides import assignment
from .sweep_file import SweepError


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its kind, panel (group), axis tags and typed config."""

    kind: str
    group: str
    tags: dict[str, Any]
    config: Any

    @property
    def short_tags(self) -> dict[str, Any]:
        """The axis tags with dotted axis names shortened to their last part, as labels and ``--only`` name them."""
        return {axis.rsplit(".", 1)[-1]: value for axis, value in self.tags.items()}

    @property
    def label(self) -> str:
        """``group axis=value ...`` with dotted axis names shortened to their last part."""
        return " ".join([self.group] + [f"{axis}={value}" for axis, value in self.short_tags.items()])

    def axis_label(self, key: str) -> str | None:
        """This run's label on axis ``key`` (its short name), or its group for ``group``; None off that axis."""
        if key == "group":
            return self.group
        value = self.short_tags.get(key)
        return None if value is None else str(value)


@dataclass(frozen=True)
class Sweep:
    """The runs of one sweep file under one profile, in file order."""

    name: str
    kind: str
    description: str
    profile: str
    runs: tuple[RunSpec, ...]
    groups: tuple[str, ...] = ()
    path: Path | None = None
    overrides: dict = field(default_factory=dict)
    note: str = ""  # what loading decided for the user, e.g. where ``device: auto`` put the runs

    def __len__(self) -> int:
        return len(self.runs)

    def __iter__(self):
        return iter(self.runs)

    def group(self, name: str) -> list[RunSpec]:
        return [r for r in self.runs if r.group == name]

    @property
    def shown_overrides(self) -> dict[str, Any]:
        """The overrides that change what this sweep computes, as figures, run_info.json and hints name them
        (a None value and the default ``device: cpu`` say nothing)."""
        return {k: v for k, v in self.overrides.items() if v is not None and not (k == "device" and v == "cpu")}


def select(runs: list[RunSpec], only: Sequence[str], name: str) -> list[RunSpec]:
    """The runs kept by ``AXIS=V1,V2`` items (axis short names as in run labels, or ``group``): the values named
    for one axis add up, also over repeated items; different axes narrow down. A value no run has is an error."""
    wanted: dict[str, list[str]] = {}
    for item in only:
        key, sep, text = item.partition("=")
        values = [v.strip() for v in text.split(",") if v.strip()]
        if not sep or not key.strip() or not values:
            raise SweepError(f"--only {item!r}: expected AXIS=V1,V2, e.g. qubits=2,4")
        wanted.setdefault(key.strip(), []).extend(values)
    axes = sorted({a for s in runs for a in s.short_tags} | {"group"})
    for key, values in wanted.items():
        if key not in axes:
            raise SweepError(f"--only {key}: not an axis of {name}; its axes are {', '.join(axes)}")
        labels = list(dict.fromkeys(s.axis_label(key) for s in runs if s.axis_label(key) is not None))
        unknown = [v for v in values if v not in labels]
        if unknown:
            raise SweepError(f"--only {key}={','.join(unknown)}: no run of {name} has it; "
                             f"{key} is one of {', '.join(labels)}")
    kept = [s for s in runs if all(s.axis_label(k) in v for k, v in wanted.items())]
    if not kept:
        raise SweepError(f"--only {' '.join(only)}: no run of {name} matches")
    return kept


def command(sweep: Sweep, action: str = "run", *extra: str) -> str:
    """The ``python -m study`` line that does ``action`` on exactly this sweep: its file, profile and overrides."""
    path = f"params/{sweep.name}.yaml"
    if sweep.path is not None and sweep.path.parent.name != "params":  # a sweep file of the user's own
        rel = os.path.relpath(sweep.path)
        path = str(sweep.path) if rel.startswith("..") else rel
    over = sweep.shown_overrides
    words = ["python", "-m", "study", action, path, "--profile", sweep.profile]
    if "device" in over:
        words += ["--device", str(over.pop("device"))]
    for key, value in over.items():
        words += ["--set", assignment(key, value)]
    return shlex.join([*words, *extra])
