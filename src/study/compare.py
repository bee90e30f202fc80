"""A run next to the reference: the claims with both verdicts side by side, and ``study compare``'s figures.

The reference is a folder of runs of the same sweep file, by default the committed
``reports/paper/digests`` (:func:`study.digest.reference_digests`): its runs are the
sweep's own configurations without the overrides, under the profile a digest folder
names, or for a results store under the run's own profile. Its verdicts come from
the report drawn from those digests (``<profile>/figures/<notebook>/claims.json``) when
there is one, else they are judged from its runs. ``study compare`` draws each of the
study's figures from your runs, in colour, with the reference's curves dashed in grey
underneath, and a footer naming both (docs/commands.md).
"""
from __future__ import annotations

import contextlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import pandas as pd

from . import plots
from .config import ConfigError
from .digest import Digests, check_signed, is_digest_folder, open_results, reference_digests
from .errors import one_line
from .executors import run_sweep
from .paths import resolve_dir, shown_path
from .store import Store
from .studies import STUDIES
from .sweep import Sweep, describe_overrides, load_sweep
from .verdict import VerdictTable, settings_note
from .verdict import records as claim_records

GREY = {"color": "0.6", "linestyle": (0, (4, 2)), "linewidth": 1.0, "zorder": 1.5}  # the reference's curves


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
    checkout root (:func:`study.paths.resolve_dir`); one that is not a folder fails in one line."""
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


def overlay(fig, ref_fig) -> int:
    """Draw every curve of ``ref_fig`` into the matching axes of ``fig`` (same title and labels, else the same
    place) in dashed grey, under the run's own curves; returns how many curves were drawn."""
    by_key = {_axes_key(a): a for a in ref_fig.axes}
    drawn = 0
    for i, ax in enumerate(fig.axes):
        ref_ax = by_key.get(_axes_key(ax)) or (ref_fig.axes[i] if i < len(ref_fig.axes) else None)
        if ref_ax is None:
            continue
        for line in ref_ax.get_lines():
            ax.plot(line.get_xdata(), line.get_ydata(), label="_reference", **GREY)
            drawn += 1
        ax.relim()
        ax.autoscale_view()
    return drawn


def draw(study, results: list, reference: Reference, out: Path, names=None) -> list[Path]:
    """Each panel of ``study`` (or ``names``) from ``results`` with the reference's curves in grey; saved as PNG
    and PDF into ``out``. A panel the runs cannot draw (a data setting they lack) is left out."""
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


def compare(sweep: Sweep, results_dir: str | os.PathLike, reference: str | os.PathLike | None = None,
            out: str | os.PathLike = "reports/compare", scheduler: str | None = None, workers: int | None = None,
            progress: bool = True) -> Path:
    """Run (or load) ``sweep``, draw its figures against the reference and write ``<out>/<name>/compare.md``
    with the figures and the side-by-side claims; returns that file."""
    study = study_of(sweep)
    folder = wanted(reference, sweep) if reference is not None else _default(sweep)
    ref = load_reference(sweep, folder)
    done = run_sweep(sweep, Store(results_dir), scheduler=scheduler, workers=workers, progress=progress)
    results = [r.answering(s) for s, r in zip(sweep.runs, done)]
    over = describe_overrides(sweep.shown_overrides)
    target = Path(out) / sweep.name
    versus = f"grey dashed: the reference, {ref.describe()}"
    with plots.drawing(plots.FigureContext(sweep.profile, over if sweep.shown_overrides else "", versus)):
        figures = draw(study, results, ref, target)
    verdicts = study.claims(results)
    table = side_by_side(verdicts, sweep.profile, ref)
    lines = [f"# {sweep.name}: profile {sweep.profile}, overrides {over}, against {ref.describe()}", "",
             f"In colour: this run (profile {sweep.profile}, overrides {over}, store "
             f"{shown_path(results_dir)}). Dashed grey: the reference, {ref.describe()}.", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures if p.suffix == ".png"] + ["", table.to_markdown(), ""]
    path = target / "compare.md"
    path.write_text("\n".join(lines))
    (target / "compare.json").write_text(json.dumps(
        {"profile": sweep.profile, "overrides": sweep.shown_overrides, "reference": ref.describe(),
         "claims": claim_records(verdicts, sweep.profile), "reference_claims": ref.records},
        indent=2, default=str))
    print(table)
    print(f"[compare] wrote {shown_path(path)} and {len(figures) // 2} figures beside it")
    return path


def _default(sweep: Sweep) -> Path:
    """The committed reference digests; compare needs one even for the reference's own configuration."""
    folder = reference_digests("paper")
    if folder is None:
        raise ConfigError("no reference: reports/paper/digests is not here; name one with --reference DIR")
    return folder
