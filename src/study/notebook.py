"""What the notebooks call: load a sweep, run it through the store, keep track of outputs.

Notebooks stay thin: a ``parameters`` cell, then calls into this module,
:mod:`study.plots` and :mod:`study.studies`. Every notebook writes, next to its
figures, ``claims.json`` (its verdict table) and ``run_info.json`` (how many
runs were computed or served from the store), which ``make reproduce`` gathers
into ``summary.md``.
"""
from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import envs, plots  # noqa: F401 (envs imports gymnasium, before load's warning filter: see there)
from .calibrate import fmt_seconds
from .digest import Digests, open_results
from .executors import run_sweep
from .fileio import write_json
from .paths import params_file, resolve_dir
from .scheduling import forecast
from .sweep import Sweep, load_sweep
from .verdict import Verdict, verdict_table


def load(name: str, profile: str, overrides: Mapping[str, Any] | None = None) -> Sweep:
    """The sweep params/<name>.yaml under ``profile``; None-valued overrides are ignored.

    ``overrides`` maps dotted config keys to values, e.g. ``{"lr.variational": 0.01}``; naming a
    sweep axis (``{"dqn.target_every": [50, 100]}``) replaces that axis' values and labels."""
    # The notebook's text explains why CartPole-v0 is kept (README, "Environments"); the terminal still shows
    # gymnasium's warning, but a report's cells carry no warning output. gymnasium puts its own "once" filter
    # first when it is imported, so this one goes in after that import.
    warnings.filterwarnings("ignore", message=r".*CartPole-v0 is out of date", category=DeprecationWarning)
    clean = {k: v for k, v in (overrides or {}).items() if v is not None}
    sweep = load_sweep(params_file(name), profile, clean)
    if sweep.note:  # where device auto put the runs, in the notebook's output
        print(sweep.note)
    plots.set_context(profile)  # every figure's footer names the profile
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
          f"`python -m study run params/{sweep.name}.yaml --profile {sweep.profile}` shows progress bars.",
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
    info = {"sweep": sweep.name, "profile": sweep.profile, "runs": len(sweep.runs), "cached": cached,
            "computed": computed, "wall_seconds": wall}
    if missing:
        info["missing"] = [s.label for s in missing]
    return info


def _stored(sweep: Sweep, store, missing: list):
    """The stored runs of ``sweep`` only; prints what is missing and how to compute it."""
    have = [store.get(s.kind, s.config).answering(s) for s in sweep.runs if s not in missing]
    print(f"stored_only: {len(have)} of {len(sweep.runs)} runs of {sweep.name} ({sweep.profile}) are in {store.root}")
    how = f"compute them with: python -m study run params/{sweep.name}.yaml --profile {sweep.profile}"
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
