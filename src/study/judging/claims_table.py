"""The claims tables written from claims.json: summary.md's per-notebook rows and the README's block.

The README's table and its counts are generated: :func:`update_readme` rewrites what lies between the
marker comments of MARKERS (the table, the counts sentence and the first screen's tally) from
``reports/paper/figures/<notebook>/claims.json``, wherever in the README the markers stand; a test
checks that the committed README equals that rendering.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

OUTCOMES = ("holds", "does not hold", "not enough data")
CHANGED = {  # how a rerun's verdict can move from the reference's (details.agreement; docs/study.md#s11)
    "decides": "a rerun decides what the reference left open",
    "leaves open": "a rerun leaves open what the reference decided",
    "differs": "a rerun gives the opposite verdict",
}
MARKERS = {"matrix": ("<!-- matrix:begin -->", "<!-- matrix:end -->"),  # one line per claim part, a column per env
           "counts": ("<!-- claims-counts:begin -->", "<!-- claims-counts:end -->"),
           "tally": ("<!-- tally -->", "<!-- /tally -->")}  # the first screen's tally, inline, over every row
INLINE = ("tally",)
EXTENSION_HEADING = "This package's extension, not the paper's claim"
COVER_HEADING = "Every reference row under another seed or choice"
CHOICE_HEADING = "Under another choice than the reference's (docs/study.md#s11), beside the reference's verdict"


@dataclass(frozen=True)
class Tally:
    """The one count of a report's verdicts (docs/study.md#s9-tally): the rows that test the paper's sentences,
    and apart from them this package's extension rows. A row judged under another choice (robustness) is never
    counted here: :func:`robustness_tally` counts those."""

    paper: dict  # outcome -> rows testing the paper's sentences
    extension: dict  # outcome -> rows of this package's extension
    sensitive: int  # paper rows whose verdict flips inside a threshold's documented range

    @property
    def rows(self) -> int:
        return sum(self.paper.values())

    def sentence(self) -> str:
        """"30 of 45 verdicts on the paper's sentences hold, 5 do not hold, 10 have not enough data; 3 more rows are
        this package's extension (2 hold, 1 not enough data)": the words every page prints."""
        p = self.paper
        text = (f"{p['holds']} of {self.rows} verdicts on the paper's sentences hold, {p['does not hold']} do not "
                f"hold, {p['not enough data']} have not enough data")
        n_ext = sum(self.extension.values())
        if n_ext:
            parts = ", ".join(f"{v} {_verb(k, v)}" for k, v in self.extension.items() if v)
            text += f"; {n_ext} more rows are this package's extension ({parts})"
        return text


def _verb(outcome: str, n: int) -> str:
    return {"holds": "holds" if n == 1 else "hold", "does not hold": "does not hold" if n == 1 else "do not hold",
            "not enough data": "not enough data"}[outcome]


def tally(rows: list[dict]) -> Tally:
    """The :class:`Tally` of claims.json rows (of one notebook or many); rows under another choice are left out."""
    paper, extension, _ = split(rows)
    count = lambda rs: {k: sum(r["verdict"] == k for r in rs) for k in OUTCOMES}  # noqa: E731
    return Tally(count(paper), count(extension), sum(bool(r.get("sensitive")) for r in paper))


def robustness_tally(rows: list[dict]) -> str:
    """The robustness judgements (rows under another choice) in words, a count of their own."""
    other = [r for r in rows if r.get("choice")]
    counts = {k: sum(r["verdict"] == k for r in other) for k in OUTCOMES}
    return (f"{len(other)} robustness judgements (a reference row under another seed or choice; not verdicts of "
            f"the reference): {counts['holds']} hold, {counts['does not hold']} do not hold, "
            f"{counts['not enough data']} not enough data")


def _cell(text) -> str:
    return str(text).replace("|", "/").replace("\n", " ")


def _verdict_cell(row: dict) -> str:
    """The outcome in bold, then where it flips and what would decide it (the row's compact verdict text)."""
    notes = row.get("notes")
    return (f"**{row.get('verdict_label', row['verdict'])}**" + (" **sensitive**" if row.get("sensitive") else "")
            + (f"; {notes}" if notes else ""))


def split(rows: list[dict]) -> tuple[list[dict], list[dict], list[dict]]:
    """(rows testing the paper's sentences, rows of this package's extension, rows judged under another choice)."""
    reference = [r for r in rows if not r.get("choice")]
    return ([r for r in reference if not r.get("extension")], [r for r in reference if r.get("extension")],
            [r for r in rows if r.get("choice")])


def markdown_rows(rows: list[dict], links: list[str] | None = None) -> list[str]:
    """A Markdown claims table (claim, the paper's words, numbers, verdict[, notebook link per row]) with the
    extension rows under their own heading."""
    if links is not None:
        rows = [{**r, "_link": link} for r, link in zip(rows, links)]
    paper, extension, other = split(rows)
    head = ["| claim | the paper's words | numbers | verdict |" + (" notebook |" if links else ""),
            "|---|---|---|---|" + ("---|" if links else "")]

    def body(rs):
        return [f"| {_cell(r['claim'])} | {_cell(r.get('paper', ''))} | {_cell(r['numbers'])} | "
                f"{_cell(_verdict_cell(r))} |" + (f" {r['_link']} |" if links else "") for r in rs]

    out = (head + body(paper) + [""]) if paper else []
    if extension:
        out += [f"*{EXTENSION_HEADING}:*", ""] + head + body(extension) + [""]
    if other:
        out += [f"*{CHOICE_HEADING}:*", ""] + head + body(other) + [""]
    return out


def counts_sentence(t: Tally) -> str:
    """The tally with its sensitive rows: "30 of 45 verdicts ...; 4 of the 45 are **sensitive** (...)"."""
    return (f"{t.sentence()}. {t.sensitive} of the {t.rows} are **sensitive** (their verdict flips inside a "
            "threshold's documented range).")


def load_rows(reports: Path, notebooks: list[str]) -> list[tuple[str, list[dict]]]:
    """(notebook, its claims.json rows) for every notebook with a claims.json under reports/figures/."""
    out = []
    for name in notebooks:
        path = Path(reports) / "figures" / name / "claims.json"
        if path.exists():
            out.append((name, json.loads(path.read_text())))
    return out


def readme_blocks(reports: Path, notebooks: list[str], prefix: str = "reports/paper") -> dict[str, str]:
    """The README's generated table and counts sentence, from the claims.json files under ``reports``."""
    loaded = load_rows(reports, notebooks)
    rows = [(name, r) for name, rs in loaded for r in rs if not r.get("choice")]  # the reference's own verdicts
    counted = tally([r for _, r in rows])
    return {"matrix": matrix(rows, prefix), "counts": counts_sentence(counted), "tally": counted.sentence()}


SHORT = {"holds": "holds", "does not hold": "**does not hold**", "not enough data": "open"}  # matrix cells


def matrix(rows: list[tuple[str, dict]], prefix: str = "reports/paper") -> str:
    """The README's verdict matrix: one line per part of the paper's claims (the extension rows are counted by
    the tally and shown in summary.md), one column per environment or data setting, each cell the verdict with
    its robustness, linked to its notebook's table in summary.md; a part's "left out" row is a note in its cell.
    "open" is "not enough data"."""
    rows = [(name, r) for name, r in rows if not r.get("extension")]
    column = lambda env: env.split(" ")[0]  # noqa: E731  "CartPole-v0 first step" is CartPole's, "informative=two (...)"
    envs = list(dict.fromkeys(column(r["env"]) for _, r in rows))
    parts: dict[tuple, dict[str, list]] = {}
    for name, r in sorted(rows, key=lambda nr: int(nr[1]["id"]) if str(nr[1]["id"]).isdigit() else 0):
        parts.setdefault((r["id"], r["part"]), {}).setdefault(column(r["env"]), []).append((name, r))
    lines = ["| claim | " + " | ".join(envs) + " |", "|---|" + "---|" * len(envs)]
    for (claim, part), cells in parts.items():
        line = [f"{claim}. {_cell(part)}"]
        for env in envs:
            found = cells.get(env, [])
            main = [(n, r) for n, r in found if "left_out" not in r.get("details", {})] or found
            if not main:
                line.append("")
                continue
            name, r = main[0]
            label = r.get("verdict_label", r["verdict"]).replace(r["verdict"], SHORT[r["verdict"]], 1)
            more = len(found) - len(main)
            line.append(f"[{label}]({prefix}/summary.md#{name})" + (f" ({more} pairs left out)" if more else ""))
        lines.append("| " + " | ".join(line) + " |")
    return "\n".join(lines)


def robustness_summary(rows: list[dict], reference: list[tuple[str, dict]] | None = None) -> str:
    """The README's robustness block for the reference rows some variant reruns (``rows``, judged under another
    choice): how many agree under every rerun or stay undecided under all, then a table of the rest, one line
    per row with each rerun that decides, leaves open or reverses it (CHANGED); with ``reference`` ((notebook,
    row) of the reference), how many are not rerun."""
    if not rows:
        return "No row has been judged under another choice yet."
    reread = [r for r in rows if r["details"].get("reread")]  # the same runs read again: no new evidence
    beyond = [r for r in rows if r["details"].get("counted") is False and not r["details"].get("reread")]
    rows = [r for r in rows if r["details"].get("counted") is not False]
    by_row: dict[tuple, list[dict]] = {}
    for r in rows:
        by_row.setdefault((r["details"].get("study", ""), *r["details"].get("row", ())), []).append(r)
    status = {k: {a["details"].get("agreement") for a in alts} for k, alts in by_row.items()}
    # a rerun of part of a row is set beside the reference's verdict on those runs, which may be undecided
    agree = [k for k, s in status.items() if "agrees" in s and s <= {"agrees", "undecided"}]
    undecided = [k for k, s in status.items() if s == {"undecided"}]
    moved = [k for k, s in status.items() if s & set(CHANGED)]
    strongest = [next(kind for kind in reversed(CHANGED) if kind in status[k]) for k in moved]  # each row once
    kinds = ", ".join(f"{strongest.count(kind)} where {what}" for kind, what in CHANGED.items())
    text = (f"{len(by_row)} reference rows were judged again under another seed or choice ({len(rows)} "
            f"judgements): {len(agree)} agree under every rerun that decides them, {len(undecided)} stay not enough "
            f"data under all, and {len(moved)} move under some rerun ({kinds}; a row that moves in more than one "
            "way is counted by its strongest move)")
    if reference is not None:
        keyed = [(name, *r.get("row", ())) for name, r in reference]
        left = sorted({k[0] for k in keyed if k not in by_row})
        n_left = sum(k not in by_row for k in keyed)
        rows_are = "1 row is" if n_left == 1 else f"{n_left} rows are"
        text += f". {rows_are} not rerun ({', '.join(left)}; summary.md says why)" if n_left else ""
    if reread:
        text += (f". {len(reread)} judgements read the reference's own runs again ("
                 f"{', '.join(sorted({r['choice'] for r in reread}))}) and are not counted")
    if beyond:
        text += (f". {len(beyond)} pooled looks past the stopping rule's {beyond[0]['details']['looks_allowed']} per "
                 f"row are shown in the robustness notebook and not counted ({_listed_rows(beyond)})")
    text += "."
    if moved:  # each such row once: its reference verdict, and every rerun that moves it with its verdict
        lines = ["", "", "| row | reference | the reruns that move it |", "|---|---|---|"]
        for k in moved:
            alts = by_row[k]
            moves = "; ".join(f"{a['details']['agreement']}: {a.get('verdict_label', a['verdict'])} under "
                              f"{a['choice']}" for a in alts if a["details"].get("agreement") in CHANGED)
            lines.append(f"| {alts[0]['claim']} | {alts[0]['details'].get('reference_label', '?')} | {moves} |")
        text += "\n".join(lines)
    return text


def _listed_rows(rows: list[dict]) -> str:
    return "; ".join(f"{r['claim']} under {r['choice']}" for r in rows)


def render_readme(text: str, blocks: dict[str, str]) -> str:
    """``text`` with every marked block replaced by ``blocks``; text without the markers is unchanged."""
    for key, (begin, end) in MARKERS.items():
        block = f"{begin}{blocks[key]}{end}" if key in INLINE else f"{begin}\n{blocks[key]}\n{end}"
        text = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S).sub(lambda _, b=block: b, text)
    return text


def update_readme(readme: Path, reports: Path, notebooks: list[str]) -> bool:
    """Rewrite the README's marked blocks from ``reports``; True when the file changed."""
    if not readme.exists():
        return False
    old = readme.read_text()
    new = render_readme(old, readme_blocks(reports, notebooks))
    if new != old:
        readme.write_text(new)
    return new != old
