"""What the notebooks call: one :func:`show` from the notebook's three parameters draws the whole notebook.

A notebook holds its intro text, a ``parameters`` cell with three parameters and one code cell::

    profile = "quick"  # the sweep profile: quick, paper or smoke
    overrides = {}  # what it computes: the knobs of KNOBS and any config key, dotted ({"episodes": 50})
    options = {}  # where and how it runs: the fields of RunOptions ({"device": "cuda", "stored_only": True})

    from study import notebook
    nb = notebook.show("target_period", profile, overrides, options)

:func:`show` does what :func:`setup` does (load the sweep, find the reference, estimate, run or load what is
stored, make the output folder), then displays, in order, the circuit drawings, each figure section of the
study (``CAPTIONS`` in its module: heading, what the paper shows, what to look for, panels, tables) and the
claims table, as the last output. It returns the :class:`Notebook`, so a new cell can redraw one panel
(``nb.panels("fig5_target_returns_loss")``). Every notebook writes, next to its figures, ``claims.json`` (its
verdict table) and ``run_info.json`` (how many runs were computed or served from the store), which
``make reproduce`` gathers into ``summary.md``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import matplotlib.pyplot as plt
import numpy as np

from .base.calibrate import fmt_seconds
from .base.config import ConfigError, field, from_dict
from .base.fileio import write_json
from .base.paths import params_file, resolve_dir
from .compare import load_reference, side_by_side, wanted
from .figures import plots
from .figures.draw import OWN, draw_circuits, drawer
from .judging.verdict import Verdict, records, verdict_table
from .pipeline.executors import Execution, run_sweep
from .pipeline.overrides import check_overrides, describe_overrides
from .pipeline.scheduling import forecast
from .pipeline.specs import Sweep, command
from .pipeline.sweep import load_sweep
from .records.digest import Digests, match_key, open_results
from .studies import study

KNOBS = {"agents": "agents", "episodes": "dqn.episodes", "models": "models", "epochs": "epochs", "seed": "seed"}
"""Short names a notebook's ``overrides`` takes for the study's knobs, and the config keys they set."""

CIRCUITS_NOTE = ("The first two layers, gate names without angles, drawn by PennyLane from `study.pennylane_ref` "
                 "(the tests' gate-by-gate reference); without `pennylane` the package's own drawer draws them.")
CIRCUITS_NOTE_OWN = ("The first two layers, gate names without angles (a box per rotation, two joined dots per CZ), "
                     "drawn by the package's own drawer `study.figures.draw` from the gate list the simulator evolves: "
                     "PennyLane, which draws the tests' gate-by-gate reference `study.pennylane_ref`, is not "
                     "installed here (`pip install \"qrl-study[test]\"`).")
CLAIMS_NOTE = ("Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the "
               "profile is too small to tell. With a reference, its numbers and verdict stand beside this run's.")


def circuits_note() -> str:
    """The line above the circuit drawings, naming the drawer that draws them in this process."""
    return CIRCUITS_NOTE_OWN if drawer() == OWN else CIRCUITS_NOTE


@dataclass(frozen=True)
class RunOptions:
    """A notebook's ``options``: where and how it runs, not what it computes (that is ``overrides``)."""

    device: str = field("cpu", "cpu, cuda or auto (CUDA where it measures faster); set on every run's "
                                "config, so part of each run's identity (docs/store.md#device-is-identity)")
    scheduler: str | None = field(None, "a Dask scheduler address such as tcp://127.0.0.1:8786; None: local processes")
    workers: int | None = field(None, "local worker processes; None uses every core, 0 runs in this kernel")
    results_dir: str | os.PathLike = field("results", "the results store, shared by all notebooks; relative: from "
                                                       "the project root")
    figures_dir: str | os.PathLike = field("figures", "figures, claims.json and run_info.json go to "
                                                      "<figures_dir>/<notebook>/; relative: from the project root")
    reference: str | os.PathLike | bool | None = field(None, "runs to judge against, e.g. reports/paper/digests; None: "
                                                             "those when profile or overrides differ; False: none")
    stored_only: bool = field(False, "True: never train; draw only what the store holds and list what is missing")

    @property
    def execution(self) -> Execution:
        """Where the missing runs are computed: on ``scheduler``, or on ``workers`` here."""
        return Execution(scheduler=self.scheduler or None, workers=self.workers)

    @classmethod
    def of(cls, options: Mapping[str, Any] | RunOptions | None) -> RunOptions:
        """The options a notebook passes (a dict, or None for the defaults); an unknown key or a value of the
        wrong type fails in one line naming it, before anything is computed."""
        if isinstance(options, cls):
            return options
        known = ", ".join(cls.__dataclass_fields__)
        if options is not None and not isinstance(options, Mapping):
            raise ConfigError(f"options = {options!r}: expected a dict with some of {known}")
        unknown = [k for k in options or {} if k not in cls.__dataclass_fields__]
        if unknown:
            raise ConfigError(f"options: unknown key {unknown[0]!r}; known: {known} (what the runs compute, "
                              "such as agents or lr.variational, goes in overrides)")
        return from_dict(cls, dict(options or {}), "options")


def config_overrides(overrides: Any) -> dict[str, Any]:
    """A notebook's ``overrides`` (a dict of dotted keys or ``"k=v ..."`` text) with the short knob names of
    :data:`KNOBS` replaced by the config keys they set (``episodes`` -> ``dqn.episodes``)."""
    out: dict[str, Any] = {}
    for key, value in check_overrides(overrides).items():
        full = KNOBS.get(key, key)
        if full in out:
            raise ConfigError(f"overrides: {key!r} and {full!r} name the same config key; keep one")
        out[full] = value
    return out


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
        """A drawing of each model family of the sweep, by PennyLane or the package's own drawer
        (study.figures.draw)."""
        return draw_circuits(self.sweep)

    @property
    def context(self) -> plots.FigureContext:
        """What this notebook's figure footers name: its profile and overrides (:func:`figure_context`)."""
        return figure_context(self.sweep)

    def panels(self, *names: str) -> None:
        """Draw and save the study's panels ``names`` (default: all) into the output folder."""
        with plots.drawing(self.context):
            self.study.panels(self.results, self.out, list(names) or None)

    def claims(self):
        """Judge the paper's claims on these runs, write claims.json and run_info.json, and return the table:
        with a reference, its verdict beside each of this run's."""
        verdicts = self.study.claims(self.results)
        table = finish(self.out, verdicts, self.info)
        return side_by_side(verdicts, self.sweep.profile, self.reference) if self.reference else table

    def show(self) -> Notebook:
        """Display the whole notebook: the circuits under their heading, every figure section of the study's
        ``CAPTIONS`` (heading and narrative, then its panels and tables; a section none of whose panels has
        runs here is left out), and the claims table last."""
        _markdown(f"## {self.study.CIRCUITS_HEADING}\n\n{circuits_note()}")
        self.circuits()
        _flush_figures()
        for caption in self.study.CAPTIONS:
            with plots.drawing(self.context):
                drawn = self.study.panels(self.results, self.out, list(caption.panels)) if caption.panels else None
            if caption.panels and not drawn:  # none of its figures has runs here (a variant off this profile)
                continue
            _markdown(caption.markdown())
            if caption.panels:
                _flush_figures()
            for table in caption.tables:
                _display(getattr(self.study, table)(self.results))
        _markdown(f"## {self.study.CLAIMS_HEADING}\n\n{CLAIMS_NOTE}")
        _display(self.claims())
        return self


def _display(obj) -> None:
    from IPython.display import display  # 0.2 s (IPython), not in study claims: only when a notebook is shown

    display(obj)


def _markdown(text: str) -> None:
    """Text shown as rendered markdown in Jupyter and in the HTML export; printed as it is elsewhere."""
    from IPython import get_ipython  # 0.2 s (IPython), not in study claims: only when a notebook is shown
    from IPython.display import Markdown  # as above

    if get_ipython() is None:
        print(text)
    else:
        _display(Markdown(text))


def _flush_figures() -> None:
    """Show the figures drawn so far, in the order drawn, and close them: in one cell each then stands under its
    heading (Jupyter's inline backend would show them all at the cell's end)."""
    for number in plt.get_fignums():
        figure = plt.figure(number)
        _display(_shown_image(figure))
        plt.close(figure)


SHOWN_DPI = 100  # a figure is shown at the size of Jupyter's inline figures
SHOWN_COLOURS = 64  # the notebook's copy: a light palette PNG (the saved file and the HTML keep 256 colours)


def _shown_image(figure):
    """``figure`` as the notebook shows it: a palette PNG at Jupyter's inline size (``SHOWN_DPI``, a third of
    the inline backend's RGBA bytes). For a figure :func:`study.figures.plots.save` wrote, its metadata names that
    file, which the HTML export links at the same width instead (sharper, :func:`study.reproduce.export_html`)."""
    from IPython.display import Image  # 0.2 s (IPython), not in study claims: only when a notebook is shown

    data = plots.palette_png(figure, dpi=SHOWN_DPI, colours=SHOWN_COLOURS)
    width = int.from_bytes(data[16:20], "big")  # the IHDR chunk: width, then height, in pixels
    png = getattr(figure, "saved_png", None)
    saved = {"figure": Path(png).name} if png is not None and Path(png).exists() else None
    return Image(data=data, format="png", width=width, metadata=saved)


def show(name: str, profile: str = "quick", overrides: Any = None, options: Mapping[str, Any] | None = None
         ) -> Notebook:
    """The notebook ``name`` from its three parameters: :func:`setup`, then :meth:`Notebook.show`."""
    return setup(name, profile, overrides, options).show()


def choice_counts(sweep: Sweep) -> str:
    """For a sweep of reruns (runs tagged ``choice``, the robustness notebook), how its run count splits:
    ``; of these, 178 are the reference's runs each variant is judged against (54 distinct) and 178 reruns
    (168 distinct runs beyond the reference's own, the reruns)``; "" for any other sweep."""
    keys: dict[str, list[str]] = {}
    for spec in sweep.runs:
        if "choice" in spec.tags:
            keys.setdefault(spec.tags["choice"], []).append(match_key(spec.kind, spec.config))
    if not keys.get("alternative"):
        return ""
    ref, alt = keys.get("reference", []), keys["alternative"]
    return (f"; of these, {len(ref)} are the reference's runs each variant is judged against ({len(set(ref))} "
            f"distinct runs of the paper's notebooks, served from the store) and {len(alt)} reruns "
            f"({len(set(alt) - set(ref))} distinct runs beyond the reference's own: the reruns)")


def setup(name: str, profile: str = "quick", overrides: Any = None,
          options: Mapping[str, Any] | RunOptions | None = None) -> Notebook:
    """Everything a notebook does before its panels, from its parameters: load params/<name>.yaml under
    ``profile`` with ``overrides`` (:func:`config_overrides`), find the reference (:func:`study.compare.wanted`),
    estimate and compute what is missing (or, with ``stored_only``, load what is stored) and make the output
    folder; ``options`` are :class:`RunOptions`."""
    opts = RunOptions.of(options)
    sweep = load(name, profile, {"device": opts.device, **config_overrides(overrides)})
    shown = sweep.shown_overrides
    print(f"{sweep.description}: {len(sweep.runs)} runs, profile {profile!r}"
          + (f", overrides {describe_overrides(shown)}" if shown else "") + choice_counts(sweep))
    try:
        ref = load_reference(sweep, wanted(opts.reference, sweep))
    except ConfigError as e:
        if opts.reference is not None:  # the one named must be there
            raise
        ref = None  # the default reference lacks these runs: judge without it
        print(f"reference: none ({e})")
    if ref is not None:
        print(f"reference: {ref.describe()}; the claims table shows its verdicts beside this run's")
    results, info = compute_or_load(sweep, opts.results_dir, opts.execution, stored_only=opts.stored_only)
    if ref is not None:
        info["reference"] = ref.describe()
    return Notebook(study(name), sweep, results, info, output_folder(opts.figures_dir, name), ref)


def load(name: str, profile: str, overrides: Mapping[str, Any] | None = None) -> Sweep:
    """The sweep params/<name>.yaml under ``profile``; None-valued overrides are ignored.

    ``overrides`` maps dotted config keys to values, e.g. ``{"lr.variational": 0.01}``; naming a
    sweep axis (``{"dqn.target_every": [50, 100]}``) replaces that axis' values and labels."""
    clean = {k: v for k, v in check_overrides(overrides).items() if v is not None}
    sweep = load_sweep(params_file(name), profile, clean)
    if sweep.note:  # where device auto put the runs, in the notebook's output
        print(sweep.note)
    return sweep


def figure_context(sweep: Sweep, versus: str = "") -> plots.FigureContext:
    """The footer context of ``sweep``'s figures: its profile and the overrides it shows (``versus``: what a
    comparison draws in grey)."""
    shown = sweep.shown_overrides
    return plots.FigureContext(sweep.profile, describe_overrides(shown) if shown else "", versus)


def _when(missing: list, store, workers: int | None) -> str:
    """'about 2 h 0 min on 2 local workers' for the missing runs as study.pipeline.scheduling runs them (packs,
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
          "Interrupt the kernel to stop (finished runs are kept); options={'stored_only': True} draws only what "
          f"is stored; `{command(sweep)}` shows progress bars.",
          flush=True)


def compute_or_load(sweep: Sweep, results_dir: str | os.PathLike, execution: Execution | None = None,
                    stored_only: bool = False):
    """Compute (or load) every run of the sweep; returns its Results in sweep order and the run info.

    ``execution`` says where the missing runs are computed (None: every core of this machine), never with progress
    bars here (they go to the terminal: ``python -m study run`` / ``reproduce``). With ``stored_only`` nothing is
    trained: the stored runs come back and the missing ones are listed."""
    execution = replace(execution or Execution(), progress=False)
    store = open_results(resolve_dir(results_dir))
    if isinstance(store, Digests):  # study report: every run from its digest, nothing trained
        return store.serve(sweep)
    missing = [s for s in sweep.runs if not store.contains(s.kind, s.config)]
    if stored_only:
        return _stored(sweep, store, missing)
    if missing:
        _warn_before_compute(sweep, missing, store, execution.workers)
    results = run_sweep(sweep, store, execution)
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
    """<figures_dir>/<notebook>/, created (a relative figures_dir is taken from :func:`study.base.paths.work_root`)."""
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
    write_json(folder / "claims.json", fixed_precision(records(verdicts, profile)), default=str)
    write_json(folder / "run_info.json", fixed_precision(info), default=str)
    return verdict_table(verdicts, profile)  # never cuts a cell; marked unless the paper's settings
