"""What the notebooks call: one :func:`setup` from the notebook's parameters, then its panels and claims.

Notebooks stay thin: a ``parameters`` cell, one call to :func:`setup` (load the sweep, find the
reference, estimate, run or load what is stored, make the output folder) and a few calls on the
:class:`Notebook` it returns. Every notebook writes, next to its
figures, ``claims.json`` (its verdict table) and ``run_info.json`` (how many
runs were computed or served from the store), which ``make reproduce`` gathers
into ``summary.md``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import plots
from .calibrate import fmt_seconds
from .compare import load_reference, side_by_side, wanted
from .config import ConfigError
from .digest import Digests, open_results
from .draw import draw_circuits
from .executors import run_sweep
from .fileio import write_json
from .paths import params_file, resolve_dir
from .scheduling import forecast
from .studies import study
from .sweep import Sweep, check_overrides, command, describe_overrides, load_sweep
from .verdict import Verdict, verdict_table

KNOBS = {"agents": "agents", "episodes": "dqn.episodes", "models": "models", "epochs": "epochs", "seed": "seed"}
"""A notebook's named parameters and the config keys they set (None: the profile's value)."""


@dataclass
class Notebook:
    """A notebook after :func:`setup`: its study, sweep, results and output folder, and the reference."""

    study: Any
    sweep: Sweep
    results: list
    info: dict
    out: Path
    reference: Any = None  # study.compare.Reference, or None

    def circuits(self) -> list:
        """A drawing of each model family of the sweep (empty without PennyLane)."""
        return draw_circuits(self.sweep)

    def panels(self, *names: str) -> None:
        """Draw and save the study's panels ``names`` (default: all) into the output folder."""
        self.study.panels(self.results, self.out, list(names) or None)

    def claims(self):
        """Judge the paper's claims on these runs, write claims.json and run_info.json, and return the table:
        with a reference, its verdict beside each of this run's."""
        verdicts = self.study.claims(self.results)
        table = finish(self.out, verdicts, self.info)
        return side_by_side(verdicts, self.sweep.profile, self.reference) if self.reference else table


def setup(name: str, profile: str = "quick", *, overrides: Any = None, reference: Any = None, device: str = "cpu",
          scheduler: str | None = None, workers: int | None = None, results_dir: str | os.PathLike = "results",
          figures_dir: str | os.PathLike = "figures", stored_only: bool = False, **knobs) -> Notebook:
    """Everything a notebook does before its panels, from its parameters: load params/<name>.yaml under
    ``profile`` with the knobs (:data:`KNOBS`) and ``overrides`` (a dict of dotted keys or ``"k=v ..."`` text),
    find the reference (:func:`study.compare.wanted`), estimate and compute what is missing (or, with
    ``stored_only``, load what is stored) and make the output folder."""
    unknown = [k for k in knobs if k not in KNOBS]
    if unknown:
        raise ConfigError(f"parameter {unknown[0]!r}: unknown; known: {', '.join([*KNOBS, 'overrides'])}")
    chosen = {KNOBS[k]: v for k, v in knobs.items() if v is not None}
    sweep = load(name, profile, {**chosen, "device": device, **check_overrides(overrides)})
    shown = sweep.shown_overrides
    print(f"{sweep.description}: {len(sweep.runs)} runs, profile {profile!r}"
          + (f", overrides {describe_overrides(shown)}" if shown else ""))
    try:
        ref = load_reference(sweep, wanted(reference, sweep))
    except ConfigError as e:
        if reference is not None:  # the one named must be there
            raise
        ref = None  # the default reference lacks these runs: judge without it
        print(f"reference: none ({e})")
    if ref is not None:
        print(f"reference: {ref.describe()}; the claims table shows its verdicts beside this run's")
    results, info = run(sweep, results_dir, scheduler=scheduler, workers=workers, stored_only=stored_only)
    if ref is not None:
        info["reference"] = ref.describe()
    return Notebook(study(name), sweep, results, info, output_folder(figures_dir, name), ref)


def load(name: str, profile: str, overrides: Mapping[str, Any] | None = None) -> Sweep:
    """The sweep params/<name>.yaml under ``profile``; None-valued overrides are ignored.

    ``overrides`` maps dotted config keys to values, e.g. ``{"lr.variational": 0.01}``; naming a
    sweep axis (``{"dqn.target_every": [50, 100]}``) replaces that axis' values and labels."""
    clean = {k: v for k, v in check_overrides(overrides).items() if v is not None}
    sweep = load_sweep(params_file(name), profile, clean)
    if sweep.note:  # where device auto put the runs, in the notebook's output
        print(sweep.note)
    shown = sweep.shown_overrides
    plots.set_context(profile, describe_overrides(shown) if shown else "")  # every footer names them
    return sweep


def _when(missing: list, store, workers: int | None) -> str:
    """'about 2 h 0 min on 2 local workers' for the missing runs as study.scheduling runs them (packs,
    shards), or 'time unknown' when no estimate can be made."""
    try:
        span, tasks = forecast(missing, store, workers)
    except Exception:  # an estimate must never stop a notebook
        return "time unknown"
    if workers == 0:
        return f"about {fmt_seconds(span)} in this process"
    n = max(1, min(workers or os.cpu_count() or 1, tasks))
    return f"about {fmt_seconds(span)} on {n} local worker{'s' if n > 1 else ''}"


def _warn_before_compute(sweep: Sweep, missing: list, store, workers: int | None) -> None:
    """One clear line before long compute starts: runs missing, estimated time, how to stop."""
    when = _when(missing, store, workers)
    head = "WARNING: profile 'paper' (the paper's settings): " if sweep.profile == "paper" else ""
    print(f"{head}{len(missing)} of {len(sweep.runs)} runs are not stored and will be computed now ({when}). "
          "Interrupt the kernel to stop (finished runs are kept); stored_only=True draws only what is stored; "
          f"`{command(sweep)}` shows progress bars.",
          flush=True)


def run(sweep: Sweep, results_dir: str | os.PathLike, scheduler: str | None = None, workers: int | None = None,
        stored_only: bool = False):
    """Run (or load) every run of the sweep; returns its Results in sweep order and the run info.

    No progress bars here (they go to the terminal: ``python -m study run`` / ``reproduce``). With
    ``stored_only`` nothing is trained: the stored runs come back and the missing ones are listed."""
    store = open_results(resolve_dir(results_dir))
    if isinstance(store, Digests):  # study report: every run from its digest, nothing trained
        return store.serve(sweep)
    missing = [s for s in sweep.runs if not store.contains(s.kind, s.config)]
    if stored_only:
        return _stored(sweep, store, missing)
    if missing:
        _warn_before_compute(sweep, missing, store, workers)
    results = run_sweep(sweep, store, scheduler=scheduler or None, workers=workers, progress=False)
    print(results.summary())
    return [r.answering(s) for s, r in zip(sweep.runs, results)], _info(sweep, results.cached, results.computed,
                                                                         results.wall_seconds)


def _info(sweep: Sweep, cached: int, computed: int, wall: float, missing: list | None = None) -> dict:
    info = {"sweep": sweep.name, "profile": sweep.profile, "overrides": sweep.shown_overrides,
            "runs": len(sweep.runs), "cached": cached, "computed": computed, "wall_seconds": wall}
    if missing:
        info["missing"] = [s.label for s in missing]
    return info


def _stored(sweep: Sweep, store, missing: list):
    """The stored runs of ``sweep`` only; prints what is missing and how to compute it."""
    have = [store.get(s.kind, s.config).answering(s) for s in sweep.runs if s not in missing]
    print(f"stored_only: {len(have)} of {len(sweep.runs)} runs of {sweep.name} ({sweep.profile}) are in {store.root}")
    how = f"compute them with: {command(sweep)}"
    if not have:
        raise LookupError(f"stored_only: none of the {len(sweep.runs)} runs of {sweep.name} ({sweep.profile}) "
                          f"is in {store.root}; {how}")
    if missing:
        print(f"missing ({len(missing)}): " + "; ".join(s.label for s in missing))
        print(how)
    return have, _info(sweep, len(have), 0, 0.0, missing)


def output_folder(figures_dir: str | os.PathLike, notebook: str) -> Path:
    """<figures_dir>/<notebook>/, created (a relative figures_dir is taken from :func:`study.paths.work_root`)."""
    folder = resolve_dir(figures_dir) / notebook
    folder.mkdir(parents=True, exist_ok=True)
    return folder


FLOAT_DIGITS = 6  # significant digits of every float in claims.json and run_info.json


def fixed_precision(obj, digits: int = FLOAT_DIGITS):
    """obj with every float (numpy's too, and arrays' elements) rounded to ``digits`` significant digits:
    the last digits of a sum differ between machines and library versions, the committed reference must not."""
    if isinstance(obj, Mapping):
        return {k: fixed_precision(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [fixed_precision(v, digits) for v in obj]
    if isinstance(obj, np.ndarray):
        return fixed_precision(obj.tolist(), digits)
    if isinstance(obj, (float, np.floating)):
        return float(f"{float(obj):.{digits}g}")
    if isinstance(obj, (np.integer, np.bool_)):
        return obj.item()
    return obj


def finish(folder: Path, verdicts: list[Verdict], info: Mapping | list[Mapping]):
    """Write claims.json and run_info.json into folder; return the verdict table for display."""
    profile = (info[0] if isinstance(info, list) and info else info or {}).get("profile")
    write_json(folder / "claims.json", fixed_precision([v.record(profile) for v in verdicts]), default=str)
    write_json(folder / "run_info.json", fixed_precision(info), default=str)
    return verdict_table(verdicts, profile)  # never cuts a cell; marked unless the paper's settings
