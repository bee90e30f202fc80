"""A run next to the reference: the claims with both verdicts side by side, and ``study compare``'s figures.

The reference is a folder of runs of the same sweep file, by default the committed
``reports/paper/digests`` (:func:`study.records.digest.reference_digests`): its runs are the
sweep's own configurations without the overrides, under the profile a digest folder
names, or for a results store under the run's own profile. Its verdicts come from
the report drawn from those digests (``<profile>/figures/<notebook>/claims.json``) when
there is one, else they are judged from its runs. ``study compare`` draws each of the
study's figures from your runs, with each reference curve dashed underneath in the colour of
your run of the same label and in the legend, and a footer naming both, into a folder of its
own per notebook, profile and overrides, listed by ``index.html`` (docs/commands.md).
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from .base.config import ConfigError
from .base.errors import one_line
from .base.fileio import write_json, write_text
from .base.paths import resolve_dir, shown_path
from .figures import plots
from .judging.verdict import VerdictTable, settings_note
from .judging.verdict import records as claim_records
from .pages import INDEX, markdown_page, page_nav
from .pipeline.executors import Execution, run_sweep
from .pipeline.overrides import describe_overrides
from .pipeline.specs import Sweep
from .pipeline.sweep import load_sweep
from .records.digest import Digests, check_signed, is_digest_folder, open_results, reference_digests
from .records.store import Store
from .studies import STUDIES

REFERENCE_DASHES = (0, (4, 2))  # every reference curve, whatever the line style of the run it matches
REFERENCE_LINE = {"linestyle": REFERENCE_DASHES, "linewidth": 1.0, "alpha": 0.85, "zorder": 1.5}
UNMATCHED = ("0.45", "0.65", "0.3", "0.75")  # greys for reference curves no run of yours is labelled as
REFERENCE_SUFFIX = " (reference)"  # a reference curve's legend label: its run's label, then this


@dataclass(frozen=True)
class Reference:
    """The runs a notebook or command is judged against: folder, profile, its runs and its claims.json records."""

    folder: Path
    profile: str
    results: list
    records: list[dict]

    def describe(self, root: Path | None = None) -> str:
        """``reports/paper/digests (profile paper)``."""
        return f"{shown_path(self.folder, root)} (profile {self.profile})"


def study_of(sweep: Sweep):
    """The study module that reads ``sweep``'s file; a sweep no study reads fails in one line."""
    found = next((m for m in STUDIES.values() if Path(m.PARAMS).stem == sweep.name), None)
    if found is None:
        raise ConfigError(f"{sweep.name}: no study reads this sweep file; studies: {', '.join(STUDIES)}")
    return found


def wanted(reference: Any, sweep: Sweep) -> Path | None:
    """The folder ``reference`` names: None picks the committed reference digests whenever the sweep's profile
    differs from theirs or an override is set; False or "" picks none. A relative folder is taken from the
    checkout root (:func:`study.base.paths.resolve_dir`); one that is not a folder fails in one line."""
    if reference is False or reference == "":
        return None
    if reference is None:
        if sweep.profile == "paper" and not sweep.shown_overrides:
            return None  # the run is the reference's own configuration
        return reference_digests("paper")
    if not isinstance(reference, (str, os.PathLike)):
        raise ConfigError(f"reference = {reference!r}: expected a folder of runs (a results store or digests, "
                          "e.g. 'reports/paper/digests'), None for the committed reference or False for none")
    folder = resolve_dir(reference)
    if not folder.is_dir():
        raise ConfigError(f"reference {str(reference)!r}: no such folder (a results store or digests, e.g. "
                          "reports/paper/digests)")
    return folder


def load_reference(sweep: Sweep, folder: Path | None) -> Reference | None:
    """The reference runs of ``sweep`` in ``folder`` and their verdict records; None without a folder."""
    if folder is None:
        return None
    digests = is_digest_folder(folder)
    if digests:
        check_signed(folder)  # an edited digest or claims.json is named before anything is drawn
    profile = json.loads((folder / "index.json").read_text()).get("profile", "paper") if digests else sweep.profile
    plain = load_sweep(sweep.path, profile) if sweep.path else sweep
    results = _stored(plain, folder)
    if not results:
        raise ConfigError(f"reference {folder}: none of the {len(plain.runs)} runs of {sweep.name} "
                          f"(profile {profile}) is there")
    report = folder.parent / "figures" / sweep.name / "claims.json"
    if digests and report.exists():  # the report drawn from these digests
        try:
            records = json.loads(report.read_text())
        except (OSError, ValueError, RecursionError) as e:
            raise ConfigError(f"{report}: cannot be read ({one_line(e)})") from None
    else:
        records = claim_records(study_of(sweep).claims(results), profile)
    return Reference(folder, profile, results, records)


def _stored(sweep: Sweep, folder: Path | str) -> list:
    """The runs of ``sweep`` in ``folder`` (a store or digests), in sweep order; missing ones are left out."""
    source = open_results(folder)
    if isinstance(source, Digests):
        with contextlib.redirect_stdout(io.StringIO()):  # its serving notes are not this run's
            return source.serve(sweep)[0]
    return [source.get(s.kind, s.config).answering(s) for s in sweep.runs if source.contains(s.kind, s.config)]


def _key(record: dict) -> tuple:
    return record.get("id"), record.get("part"), record.get("env")


class SideBySide(VerdictTable):
    """A claims table with this run's numbers and verdict next to the reference's (a row one side lacks
    shows ``-`` on the other)."""

    columns = ("claim", "numbers", "verdict", "reference numbers", "reference verdict")

    def __init__(self, yours: list[dict], reference: list[dict], profile: str | None, versus: str):
        theirs: dict[tuple, list[dict]] = {}
        for r in reference:
            theirs.setdefault(_key(r), []).append(r)
        rows = []
        for r in yours:
            other = theirs.get(_key(r)) or [{}]
            ref = other.pop(0) if other[0] else {}
            rows.append([r["claim"], r["numbers"], r.get("verdict_label", r["verdict"]),
                         ref.get("numbers", "-"), ref.get("verdict_label", ref.get("verdict", "-"))])
        rows += [[r["claim"], "-", "-", r["numbers"], r.get("verdict_label", r["verdict"])]
                 for left in theirs.values() for r in left if r]
        self.verdicts = rows
        self.note = " ".join(x for x in (settings_note(profile), f"Reference: {versus}.") if x)
        self.frame = pd.DataFrame(rows, columns=list(self.columns))


def side_by_side(verdicts, profile: str, reference: Reference) -> SideBySide:
    """This run's verdicts next to the reference's."""
    return SideBySide(claim_records(verdicts, profile), reference.records, profile, reference.describe())


def print_claims(sweep: Sweep, results_dir: str | os.PathLike, reference: str | os.PathLike) -> SideBySide:
    """Print (and return) the side-by-side claims of the stored runs of ``sweep`` against ``reference``."""
    ref = load_reference(sweep, wanted(os.path.abspath(reference), sweep))
    results = _stored(sweep, os.path.abspath(results_dir))
    table = side_by_side(study_of(sweep).claims(results), sweep.profile, ref)
    print(f"{sweep.name}, profile {sweep.profile}, overrides {describe_overrides(sweep.shown_overrides)}: "
          f"{len(table)} claims against {ref.describe()}")
    print(table)
    return table


# --------------------------------------------------------------------------- figures


def _axes_key(ax) -> tuple:
    return ax.get_title(), ax.get_xlabel(), ax.get_ylabel()


def _labelled(lines) -> dict:
    return {ln.get_label(): ln for ln in lines if not ln.get_label().startswith("_")}


def _home(legend_axes: list, labels) -> Any:
    """The legend of the block an axes belongs to: the one that lists most of its curves (else the first)."""
    labels = set(labels)
    return max(legend_axes, key=lambda a: len(labels & set(_legend_entries(a))), default=None)


def _legend_entries(ax) -> dict:
    legend = ax.get_legend()
    return dict(zip((t.get_text() for t in legend.get_texts()), legend.legend_handles)) if legend else {}


def overlay(fig, ref_fig) -> int:
    """Draw every curve of ``ref_fig`` into the matching axes of ``fig`` (same title and labels, else the same
    place), dashed, under the run's own curves: in the colour of the run of the same label (``C = 500`` over
    ``C = 500``), else in grey, and each in the legend as its run's label with `` (reference)``, next to the
    run it matches. Returns how many curves were drawn."""
    by_key = {_axes_key(a): a for a in ref_fig.axes}
    legend_axes = [a for a in fig.axes if a.get_legend() is not None]
    added: dict[int, dict] = {id(a): {} for a in legend_axes}
    greys: dict[str, str] = {}
    drawn = 0
    for i, ax in enumerate(fig.axes):
        ref_ax = by_key.get(_axes_key(ax)) or (ref_fig.axes[i] if i < len(ref_fig.axes) else None)
        if ref_ax is None:
            continue
        own = _labelled(ax.get_lines())
        home = _home(legend_axes, own)
        for line in ref_ax.get_lines():
            label = line.get_label()
            mine = own.get(label)
            colour = mine.get_color() if mine is not None else greys.setdefault(label, UNMATCHED[len(greys) % 4])
            shown = f"{label}{REFERENCE_SUFFIX}" if not label.startswith("_") else "_reference"
            (ref_line,) = ax.plot(line.get_xdata(), line.get_ydata(), color=colour, label=shown,
                                  marker=line.get_marker(), markersize=3, **REFERENCE_LINE)
            if home is not None and not label.startswith("_"):
                added[id(home)].setdefault(shown, ref_line)
            drawn += 1
        ax.relim()
        ax.autoscale_view()
    for ax in legend_axes:  # each reference entry after the run it matches, the unmatched ones last
        entries, extra = _legend_entries(ax), added[id(ax)]
        merged: dict = {}
        for label, handle in entries.items():
            merged[label] = handle
            if f"{label}{REFERENCE_SUFFIX}" in extra:
                merged[f"{label}{REFERENCE_SUFFIX}"] = extra.pop(f"{label}{REFERENCE_SUFFIX}")
        merged.update(extra)
        ax.legend(list(merged.values()), list(merged), loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7,
                  frameon=False, borderaxespad=0.0)
    return drawn


def draw(study, results: list, reference: Reference, out: Path, names=None) -> list[Path]:
    """Each panel of ``study`` (or ``names``) from ``results`` with the reference's curves (:func:`overlay`);
    saved as PNG and PDF into ``out``. A panel the runs cannot draw (a data setting they lack) is left out."""
    saved = []
    for name in names or study.PANELS:
        try:
            ref_fig = study.PANELS[name](reference.results)
            fig = study.PANELS[name](results)
        except (KeyError, ValueError, IndexError) as e:  # e.g. supervised without one data setting
            print(f"{name}: left out ({e})")
            continue
        overlay(fig, ref_fig)
        saved += plots.save(fig, out, name)
        plt.close(ref_fig)
        plt.close(fig)
    return saved


def folder_name(sweep: Sweep) -> str:
    """``target_period-quick-lr.variational=0.01``: a comparison's folder, from its notebook, profile and
    overrides, so that each comparison keeps its own (a long one is cut and ends in a hash of the whole)."""
    over = describe_overrides(sweep.shown_overrides) if sweep.shown_overrides else ""
    slug = re.sub(r"[^A-Za-z0-9.=+-]+", "_", over.replace(", ", "_")).strip("_")
    if len(slug) > 80:
        slug = f"{slug[:64]}-{hashlib.sha256(over.encode()).hexdigest()[:10]}"
    return "-".join(x for x in (sweep.name, sweep.profile, slug) if x)


def compare(sweep: Sweep, results_dir: str | os.PathLike, reference: str | os.PathLike | None = None,
            out: str | os.PathLike = "reports/compare", execution: Execution | None = None) -> Path:
    """Compute (or load) ``sweep`` as ``execution`` says, draw its figures against the reference and write
    ``compare.md`` (and compare.html) with the figures and the side-by-side claims into
    ``<out>/<folder_name(sweep)>/``, then ``<out>/index.html`` listing every comparison there; returns compare.md."""
    study = study_of(sweep)
    folder = wanted(reference, sweep) if reference is not None else _default(sweep)
    ref = load_reference(sweep, folder)
    done = run_sweep(sweep, Store(results_dir), execution)  # None: every core here, with progress bars
    results = [r.answering(s) for s, r in zip(sweep.runs, done)]
    over = describe_overrides(sweep.shown_overrides)
    target = Path(out) / folder_name(sweep)
    versus = f"dashed, labelled (reference): the reference, {ref.describe()}, in the colour of the run it matches"
    with plots.drawing(plots.FigureContext(sweep.profile, over if sweep.shown_overrides else "", versus)):
        figures = draw(study, results, ref, target)
    verdicts = study.claims(results)
    table = side_by_side(verdicts, sweep.profile, ref)
    title = f"{sweep.name}: profile {sweep.profile}, overrides {over}, against {ref.describe()}"
    lines = [f"# {title}", "",
             f"Solid: this run (profile {sweep.profile}, overrides {over}, store {shown_path(results_dir)}). "
             f"Dashed and labelled *(reference)*: the reference, {ref.describe()}, each curve in the colour of "
             "your run of the same label (grey where you have none).", ""]
    short = too_short(results)
    lines += [f"**{short}**", ""] if short else []
    lines += [f"![{p.stem}]({p.name})" for p in figures if p.suffix == ".png"] + ["", table.to_markdown(), ""]
    path = target / "compare.md"
    write_text(path, "\n".join(lines))
    write_text(target / "compare.html", markdown_page(f"{target.name}: compare", "\n".join(lines),
                                                      page_nav(target.name, f"../{INDEX}")))
    write_json(target / "compare.json",
               {"notebook": sweep.name, "profile": sweep.profile, "overrides": sweep.shown_overrides,
                "reference": ref.describe(), "too_short": short,
                "claims": claim_records(verdicts, sweep.profile), "reference_claims": ref.records},
               indent=2, default=str)
    index = write_index(Path(out))
    print(table)
    print(f"[compare] wrote {shown_path(path)} and {len(figures) // 2} figures beside it; every comparison: "
          f"{shown_path(index)}")
    return path


def too_short(results: list) -> str:
    """A sentence when the runs are too short to show a curve or judge a claim (one episode or none), else ""."""
    episodes = [np.shape(r.metrics["returns"])[-1] for r in results if "returns" in (getattr(r, "metrics", None) or {})]
    if episodes and max(episodes) <= 1:
        return (f"Too short to judge: {max(episodes)} episode per agent, so each curve is one point and the "
                "verdicts say only that there is not enough data; compare a longer run (e.g. PROFILE=quick).")
    return ""


def write_index(out: Path) -> Path:
    """``<out>/index.html``: every comparison folder under ``out`` (its compare.json), with its notebook,
    profile, overrides and reference, linking its page."""
    rows = []
    for record in sorted(out.glob("*/compare.json")):
        info = json.loads(record.read_text())
        name = record.parent.name
        over = describe_overrides(info.get("overrides") or {})
        rows.append(f"| [{name}]({name}/compare.html) | {info.get('notebook', name.split('-')[0])} | "
                    f"{info.get('profile', '?')} | `{over}` | {info.get('reference', '?')} |"
                    + (" too short to judge |" if info.get("too_short") else " |"))
    text = "\n".join(["# Comparisons against the reference", "",
                      "Each `study compare` (`make compare`) writes its own folder, named from the notebook, "
                      "profile and overrides.", "",
                      "| comparison | notebook | profile | overrides | reference | note |", "|---|---|---|---|---|---|",
                      *rows, ""])
    path = out / INDEX
    write_text(path, markdown_page("compare: every comparison", text,
                                   '<nav class="qrl-nav"><b>index.html: every comparison</b></nav>'))
    return path


def _default(sweep: Sweep) -> Path:
    """The committed reference digests; compare needs one even for the reference's own configuration."""
    folder = reference_digests("paper")
    if folder is None:
        raise ConfigError("no reference: reports/paper/digests is not here; name one with --reference DIR")
    return folder
