"""`make reproduce`: every notebook headless, its sweep first in the terminal, then summary.md.

For each notebook, reproduce first runs its sweep (``params/<name>.yaml``) into the
results store *in the terminal*, with tqdm progress bars per run; the notebook then
executes with papermill and finds every run stored, so the executed notebook holds
figures and tables, not progress bars. Outputs: ``reports/<profile>/<name>.ipynb`` and
``.html``; figures, ``claims.json``, ``run_info.json`` and ``reproduce.json`` (runs,
outcome) in ``reports/<profile>/figures/<name>/``; ``index.html`` linking them all.

The same digests give the same bytes (docs/study.md#s5-same-bytes): no time, host or cell id
that changes between executions is written to a report; run times go to the untracked
``reports/<profile>/run_times.json``.

A failing sweep or notebook does not stop the others: it is reported in summary.md,
one line each (notebook, cell, cause), and its partial notebook is kept as
``<name>.failed.ipynb``. ``summary.md`` covers every notebook present in the report
folder, so ``reproduce --notebook X`` updates X and keeps the others.
"""
from __future__ import annotations

import html
import json
import logging
import re
import time
from collections import Counter
from pathlib import Path

from .base.config import ConfigError
from .base.errors import one_line
from .base.fileio import write_text
from .base.paths import project_root, resolve_dir, shown_path, work_root
from .judging.claims_table import COVER_HEADING, load_rows, markdown_rows, robustness_summary, robustness_tally
from .judging.claims_table import tally as count_verdicts
from .judging.verdict import settings_note
from .pages import (
    INDEX,
    NO_ICON,
    NOTEBOOK_CSS,
    PAGE_STYLE,
    SUMMARY,
    SUMMARY_HTML,
    markdown_page,
    page_nav,
    page_problems,
    weight,
    weight_problems,
)
from .pipeline.executors import Execution, run_sweep
from .pipeline.overrides import describe_overrides
from .pipeline.sweep import load_sweep
from .records.digest import Digests, MissingDigests, open_results
from .records.store import environment_meta
from .studies import STUDIES, names, study

STATUS = "reproduce.json"  # per notebook, next to its figures: runs, ok / error
RUN_TIMES = "run_times.json"  # per report folder, untracked: seconds per notebook
INJECTED_ID = "injected-parameters"  # the id of papermill's parameters cell (papermill draws a random one)


def notebook_names() -> list[str]:
    """Every notebook in reproduce order: the study.studies registry."""
    return names()


def _params_file(name: str) -> str:
    """The sweep file of a notebook, relative to the project root: its study's PARAMS, else params/<name>.yaml."""
    try:
        return study(name).PARAMS
    except ConfigError:  # a notebook without a study module
        return f"params/{name}.yaml"


def available_notebooks(root: Path) -> list[str]:
    """The notebooks of :func:`notebook_names` present in <root>/notebooks, in order."""
    return [n for n in notebook_names() if (root / "notebooks" / f"{n}.ipynb").exists()]


def run_sweep_first(root: Path, name: str, profile: str, device: str, scheduler: str | None,
                    results: Path, progress: bool, overrides: dict | None = None) -> dict:
    """Run the notebook's sweep into the store here, with terminal progress; its run counts."""
    path = root / _params_file(name)
    if not path.exists():
        return {"runs": 0, "computed": 0, "cached": 0}
    sweep = load_sweep(path, profile, {"device": device, **(overrides or {})})  # the notebook's own: same hashes
    if sweep.note:  # where device auto put the runs
        print(f"[reproduce] {name}: {sweep.note}", flush=True)
    store = open_results(results)
    if isinstance(store, Digests):  # study report: every run comes from its digest, nothing is computed
        return store.counts(sweep)
    res = run_sweep(sweep, store, Execution(scheduler=scheduler or None, progress=progress))
    return {"runs": len(res), "computed": res.computed, "cached": res.cached}


def execute_notebook(root: Path, name: str, out_dir: Path, parameters: dict, cwd: Path | None = None) -> float:
    """Execute one notebook with papermill into out_dir (.ipynb and .html); returns seconds taken.

    A failing cell raises PapermillExecutionError and leaves ``<name>.failed.ipynb``."""
    import papermill as pm  # 4.3 s (a Jupyter client): only when a notebook is executed

    out_dir.mkdir(parents=True, exist_ok=True)
    target, partial = out_dir / f"{name}.ipynb", out_dir / f".{name}.partial.ipynb"
    t0 = time.perf_counter()
    try:
        # The kernel logs only what is fatal: its start-up notice about unencrypted local TCP, and the ZMQ
        # errors of a kernel that a Ctrl-C stops while it sends, are not the user's concern (a cell's own
        # error is in the notebook and fails the execution).
        pm.execute_notebook(str(root / "notebooks" / f"{name}.ipynb"), str(partial), parameters=parameters,
                            cwd=str(cwd or root), kernel_name="python3", progress_bar=False,
                            extra_arguments=["--log-level=CRITICAL"])
    except KeyboardInterrupt:  # stopped: the previous report stays as it was
        partial.unlink(missing_ok=True)
        # The client's pending tasks then fail with DeadKernelError, which asyncio would log with a traceback
        # when they are collected ("Task exception was never retrieved"): the interruption is the one line.
        logging.getLogger("asyncio").setLevel(logging.CRITICAL)
        raise
    except Exception:
        if partial.exists():
            partial.replace(out_dir / f"{name}.failed.ipynb")
        raise
    _clean_notebook(partial, target, cwd or root)
    partial.replace(target)  # only a fully executed notebook gets the final name
    export_html(target)
    return time.perf_counter() - t0


TIMES = ("start_time", "end_time", "duration")  # papermill's timings, per cell and per notebook


def _clean_notebook(executed: Path, target: Path, base: Path) -> None:
    """The executed notebook without what changes from one execution to the next: papermill's input and
    output paths relative to ``base`` (no machine paths), no timings or execution timestamps, a fixed id
    for the injected-parameters cell, and one output per run of printed text (the kernel splits a cell's
    prints into as many stream messages as its timing happens to give)."""
    import nbformat  # 3.4 s: only when a notebook is executed or read

    nb = nbformat.read(str(executed), as_version=4)
    meta = nb.metadata.get("papermill")
    if meta is not None:
        meta["input_path"] = shown_path(meta.get("input_path", ""), base)
        meta["output_path"] = shown_path(target, base)
        for key in TIMES:
            meta.pop(key, None)
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
        for key in TIMES:
            cell.metadata.get("papermill", {}).pop(key, None)
        if "injected-parameters" in cell.metadata.get("tags", []):
            cell["id"] = INJECTED_ID
        if cell.cell_type == "code":
            cell.outputs = _joined_streams(cell.outputs)
    nbformat.write(nb, str(executed))


def _joined_streams(outputs: list) -> list:
    """Consecutive stream outputs of the same stream (stdout, stderr) as one, as Jupyter shows them."""
    joined: list = []
    for out in outputs:
        last = joined[-1] if joined else None
        if (out.get("output_type") == "stream" and last is not None and last.get("output_type") == "stream"
                and last.get("name") == out.get("name")):
            last["text"] = last["text"] + out["text"]
        else:
            joined.append(out)
    return joined


# The lab template without its network scripts: require.js (widgets), MathJax (no page has TeX) and mermaid (no
# page has a diagram) come from a CDN, so offline each is a console error; a bar links back to the index. The
# lab style sheet (a quarter of a megabyte, the same on every page) is cut out between two markers, written
# once as notebook.css beside the pages, and linked (:func:`_shared_css`).
CSS_MARKERS = ("<!--qrl-css-begin-->", "<!--qrl-css-end-->")
PAGE_TEMPLATE = """{%- extends 'index.html.j2' -%}
{%- block html_head_js_requirejs -%}{%- endblock html_head_js_requirejs -%}
{%- block html_head_js_mathjax -%}{%- endblock html_head_js_mathjax -%}
{%- block html_head_js_mermaidjs -%}{%- endblock html_head_js_mermaidjs -%}
{%- block notebook_css -%}{{ resources.qrl_css_begin }}{{ super() }}{{ resources.qrl_css_end }}
{%- endblock notebook_css -%}
{%- block html_head_css -%}{{ resources.qrl_icon }}<style type="text/css">{{ resources.qrl_style }}</style>
{%- endblock html_head_css -%}
{%- block body_header -%}{{ super() }}
{{ resources.qrl_nav }}
{%- endblock body_header -%}
"""


def _linked_figures(nb, notebook: Path) -> int:
    """Point each figure output saved beside the report (its metadata names the file, study.notebook) at that
    file, so the HTML links ``figures/<name>/<file>.png`` instead of embedding the image a second time."""
    linked = 0
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            name = out.get("metadata", {}).get("image/png", {}).get("figure")
            rel = f"figures/{notebook.stem}/{name}"
            if name and (notebook.parent / rel).exists():
                out.metadata["filenames"] = {"image/png": rel}
                linked += 1
    return linked


def export_html(notebook: Path) -> Path:
    """<notebook>.html: titled with the notebook's name, a bar back to index.html, no network script, its
    figures linked from ``figures/<name>/`` where they are saved there, claims tables left-aligned. The
    notebook's own defaults cell is left out; the injected-parameters cell shows what ran (every parameter)."""
    import jinja2  # nbconvert's own dependency, loaded with it: only when a report is exported
    import nbformat  # 4.2 s with nbconvert and traitlets: only when a report is exported
    from nbconvert import HTMLExporter  # as above
    from traitlets.config import Config  # as above

    c = Config()
    c.TagRemovePreprocessor.enabled = True
    c.TagRemovePreprocessor.remove_cell_tags = ("parameters",)
    exporter = HTMLExporter(config=c, extra_loaders=[jinja2.DictLoader({"qrl_page.html.j2": PAGE_TEMPLATE})],
                            template_file="qrl_page.html.j2")
    nb = nbformat.read(str(notebook), as_version=4)
    _linked_figures(nb, notebook)
    resources = {"metadata": {"name": f"{notebook.stem}: qrl-study report"}, "qrl_style": PAGE_STYLE,
                 "qrl_icon": NO_ICON, "qrl_nav": page_nav(notebook.stem), "qrl_css_begin": CSS_MARKERS[0],
                 "qrl_css_end": CSS_MARKERS[1]}
    page, _ = exporter.from_notebook_node(nb, resources=resources)
    path = notebook.with_suffix(".html")
    write_text(path, _shared_css(page, notebook.parent))  # atomic: an interrupted export leaves the previous HTML
    return path


def _shared_css(page: str, folder: Path) -> str:
    """The page with its lab style sheet (between CSS_MARKERS) replaced by a link to ``folder``/notebook.css,
    which is written with that style sheet where it differs."""
    head, rest = page.split(CSS_MARKERS[0], 1)
    styles, tail = rest.split(CSS_MARKERS[1], 1)
    css = "\n".join(re.findall(r"<style[^>]*>(.*?)</style>", styles, flags=re.S)).strip() + "\n"
    sheet = folder / NOTEBOOK_CSS
    if not sheet.is_file() or sheet.read_text(encoding="utf-8") != css:
        write_text(sheet, css)
    return f'{head}<link rel="stylesheet" href="{NOTEBOOK_CSS}">{tail}'


def stderr_outputs(notebook: Path) -> list[str]:
    """The stderr stream texts of an executed notebook (reproduce keeps them out; the test checks)."""
    import nbformat  # 3.4 s: only when a notebook is read

    nb = nbformat.read(str(notebook), as_version=4)
    return [o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
            if o.get("output_type") == "stream" and o.get("name") == "stderr"]


def reproduce_one(root: Path, name: str, profile: str, out: Path, results: Path, device: str = "cpu",
                  scheduler: str | None = None, progress: bool = True, overrides: dict | None = None) -> dict:
    """Sweep in the terminal, then the notebook; writes and returns its status (never raises on failure).

    Ctrl-C leaves the previous report of the notebook as it was: a notebook replaces its files only once it
    has run to the end (:func:`execute_notebook`)."""
    status: dict = {"notebook": name, "profile": profile, "ok": False, "stage": "sweep"}
    t0 = time.perf_counter()
    stale = (out / f"{name}.ipynb", out / f"{name}.html", out / f"{name}.failed.ipynb")
    try:
        status.update(run_sweep_first(root, name, profile, device, scheduler, results, progress, overrides))
        status["stage"] = "notebook"
        print(f"[reproduce] {name}: runs ready; executing the notebook", flush=True)
        base = work_root()
        # every parameter, overrides too where there are none: the page shows what the call below it uses
        params = {"profile": profile, "overrides": dict(overrides or {}),
                  "options": {"device": device, "scheduler": scheduler, "results_dir": shown_path(results, base),
                              "figures_dir": shown_path(out / "figures", base)}}
        started = time.time()
        execute_notebook(root, name, out, params, cwd=base)
        _remove_older_figures(out / "figures" / name, started)
        (out / f"{name}.failed.ipynb").unlink(missing_ok=True)
        status["ok"] = True
    except KeyboardInterrupt:
        raise
    except Exception as e:  # one notebook's failure must not stop the others
        for path in stale[:2]:  # its old notebook would no longer match the status written below
            path.unlink(missing_ok=True)
        if status["stage"] == "sweep":
            stale[2].unlink(missing_ok=True)
        status["missing"] = isinstance(e, MissingDigests)  # a report of runs not made yet: listed, not failed
        status["error"] = str(e) if status["missing"] else one_line(e)
    folder = out / "figures" / name
    folder.mkdir(parents=True, exist_ok=True)
    write_text(folder / STATUS, json.dumps(status, indent=2) + "\n")
    status["seconds"] = time.perf_counter() - t0
    _record_run_time(out, name, status["seconds"])
    return status


def _remove_older_figures(folder: Path, since: float) -> None:
    """Remove the figures of ``folder`` this execution did not write (a panel renamed or dropped since), so
    the report lists only what its notebook drew; called only after the notebook ran to its end."""
    for path in [*folder.glob("*.png"), *folder.glob("*.pdf")]:
        if path.stat().st_mtime < since:
            path.unlink()


def _record_run_time(out: Path, name: str, seconds: float) -> None:
    """Add a notebook's run time to ``out/run_times.json`` (untracked: a time differs on every run)."""
    times = _read_json(out / RUN_TIMES) or {}
    times[name] = round(seconds, 1)
    write_text(out / RUN_TIMES, json.dumps(times, indent=2, sort_keys=True) + "\n")


def reproduce(
    profile: str = "paper",
    scheduler: str | None = None,
    device: str = "cpu",
    reports: str | Path = "reports",
    results: str | Path = "results",
    notebooks: list[str] | None = None,
    root: Path | None = None,
    progress: bool = True,
    overrides: dict | None = None,
) -> Path:
    """Reproduce ``notebooks`` (default: all) for ``profile``; writes reports/<profile>/summary.md, returns it.

    Relative ``reports`` and ``results`` are taken from the checkout root (:func:`study.base.paths.work_root`)."""
    root = root or project_root()
    out = resolve_dir(reports) / profile
    results = resolve_dir(results)
    names = notebooks or available_notebooks(root)
    for i, name in enumerate(names, 1):
        print(f"[reproduce] {i}/{len(names)} {name} (profile {profile}): running its sweep", flush=True)
        s = reproduce_one(root, name, profile, out, results, device, scheduler, progress, overrides)
        done = (f"done in {s['seconds']:.0f} s" if s["ok"] else f"not in this report yet: {s['error']}"
                if s.get("missing") else f"FAILED ({s['stage']}): {s['error']}")
        print(f"[reproduce] {i}/{len(names)} {name}: {done}", flush=True)
    path = out / SUMMARY
    text = summary_markdown(profile, out)
    write_text(path, text)
    write_text(out / SUMMARY_HTML, markdown_page(f"summary: qrl-study reproduction, profile {profile}", text,
                                                 page_nav(SUMMARY_HTML)))
    write_text(out / INDEX, index_html(profile, out))
    bad = [s["notebook"] for s in failed(statuses(out))]
    for problem in page_problems(out) + weight_problems(out):  # no title, back link or charset; the network; weight
        print(f"[reproduce] page check: {problem}", flush=True)
    parts = weight(out)
    print(f"[reproduce] {shown_path(out)}: {parts['total'] / 1e6:.1f} MB ("
          + ", ".join(f"{k} {v / 1e6:.1f}" for k, v in parts.items() if k != "total") + ")", flush=True)
    print(f"[reproduce] {tally(out)}", flush=True)
    print(f"[reproduce] wrote {path}" + (f"; failed: {', '.join(bad)}" if bad else ""), flush=True)
    return path


def every_row(out: Path) -> list[dict]:
    """The claims.json rows of every notebook reported in ``out``, robustness judgements included."""
    return [r for n in reported_notebooks(out) for r in _read_json(out / "figures" / n / "claims.json") or []]


def tally(out: Path) -> str:
    """``verdicts: <the one tally> (over 6 notebooks)``: claims_table.tally of every notebook reported in ``out``,
    the words README, summary.md and index.html print."""
    return f"verdicts: {count_verdicts(every_row(out)).sentence()} (over {len(reported_notebooks(out))} notebooks)"


def reported_notebooks(out: Path) -> list[str]:
    """Every notebook with a report in ``out`` (executed, failed or with a status), in reproduce order."""
    found = {p.name for p in (out / "figures").glob("*") if p.is_dir() and (p / STATUS).exists()}
    found |= {p.name.split(".")[0] for p in out.glob("*.ipynb")}
    order = notebook_names()
    return [n for n in order if n in found] + sorted(found - set(order))


def statuses(out: Path) -> list[dict]:
    """The reproduce.json of every reported notebook (a bare executed notebook counts as ok)."""
    return [_read_json(out / "figures" / n / STATUS) or {"notebook": n, "ok": True} for n in reported_notebooks(out)]


def failed(stats: list[dict]) -> list[dict]:
    """The statuses that failed; a notebook without digests is not in the report yet, not a failure."""
    return [s for s in stats if not s.get("ok", True) and not s.get("missing")]


def _versions() -> dict:
    meta = environment_meta()
    return meta.get("versions", meta)


def _listed(labels: list[str]) -> str:
    """Run labels, one by one; those of a variants file's sweep counted per variant (its ``pair=`` tag)."""
    pairs = Counter(next((t[5:] for t in label.split() if t.startswith("pair=")), None) for label in labels)
    if None in pairs:
        return "; ".join(labels)
    return "; ".join(f"{pair}: {n} run{'s' * (n > 1)}" for pair, n in pairs.items())


def _section(out: Path, status: dict) -> list[str]:
    name = status["notebook"]
    folder = out / "figures" / name
    body = [f"## {name}", ""]
    if status.get("missing"):
        return body + [f"**Not in this report yet**: {status.get('error')}.", ""]
    if not status.get("ok", True):
        partial = (f" Partial notebook: [{name}.failed.ipynb]({name}.failed.ipynb)."
                   if (out / f"{name}.failed.ipynb").exists() else "")
        body += [f"**Failed** ({status.get('stage')}): {status.get('error')}.{partial}", ""]
        return body
    body += [f"Notebook: [{name}.ipynb]({name}.ipynb) ([HTML]({name}.html)); runs computed "
             f"{status.get('computed', '?')}, from the {'digests' if status.get('source') == 'digests' else 'store'} "
             f"{status.get('cached', '?')}.", ""]
    info = _read_json(folder / "run_info.json") or {}
    overrides = [i.get("overrides") for i in (info if isinstance(info, list) else [info]) if i.get("overrides")]
    if overrides:  # the runs are not the profile's own
        body += [f"Overrides: `{describe_overrides(overrides[0])}`.", ""]
    absent = (info if isinstance(info, dict) else {}).get("missing") or []
    if absent:  # drawn and judged from the runs there are; say which are not
        body += [f"**Partial**: {len(absent)} of the sweep's runs are not in it yet ({_listed(absent)}); the "
                 "figures and verdicts below use the others.", ""]
    body += [f"![{png.stem}](figures/{name}/{png.name})" for png in sorted(folder.glob("*.png"))] + [""]
    rows = _read_json(folder / "claims.json") or []
    body += markdown_rows(rows)
    cover = getattr(STUDIES.get(name), "cover", None)  # a study that judges the others' rows again (robustness)
    if cover is not None:
        body += [f"### {COVER_HEADING}", ""] + cover(load_rows(out, reported_notebooks(out))) + [""]
    return body


def summary_markdown(profile: str, out: Path) -> str:
    """summary.md over every notebook reported in ``out``: failures first, one line each; then per notebook
    its store use, figures and claims table; then versions. No date, host or run time: the same digests
    give the same summary (run times: run_times.json, untracked)."""
    stats = statuses(out)
    lines = [f"# qrl-study reproduction: profile `{profile}`", "",
             f"The notebooks' run times on the machine that wrote this are in `{RUN_TIMES}` (not tracked); "
             "[index.html](index.html) links every report and figure.", ""]
    body: list[str] = []
    for s in stats:
        body += _section(out, s)
    bad = failed(stats)
    missing = [s["notebook"] for s in stats if s.get("missing")]
    rows = every_row(out)
    counted = count_verdicts(rows)
    robust = f" {robustness_tally(rows)}." if any(r.get("choice") for r in rows) else ""
    lines.append(f"Verdicts: {counted.sentence()} ({counted.sensitive} sensitive).{robust} Notebooks: "
                 f"{len(stats) - len(bad) - len(missing)} ran, {len(bad)} failed"
                 + (f", {len(missing)} without digests ({', '.join(missing)})" if missing else "") + ".")
    lines.append("")
    if robust:  # every reference row some rerun moves, with the reruns that move it (the README links here)
        loaded = load_rows(out, reported_notebooks(out))
        reference = [(n, r) for n, rs in loaded for r in rs if not r.get("choice")]
        lines += ["**Under another seed or choice** (the robustness notebook, docs/study.md#s11): "
                  + robustness_summary([r for r in rows if r.get("choice")], reference), ""]
    note = settings_note(profile)
    lines += [f"**{note}**", ""] if note else []
    if bad:
        lines += ["## Failed", ""] + [f"- {s['notebook']} ({s.get('stage')}): {s.get('error')}" for s in bad]
        lines.append("")
    lines += body
    lines += ["## Versions", "", "```", json.dumps(_versions(), indent=2, default=str), "```", ""]
    return "\n".join(lines)


INDEX_STYLE = ("body{font-family:sans-serif;max-width:72em;margin:2em auto;padding:0 1em;color:#222}"
               "figure{display:inline-block;margin:0 1em 1em 0;vertical-align:top}"
               "figure img{max-width:34em;border:1px solid #ddd}figcaption{font-size:90%}")


def panel_headings(name: str) -> dict[str, str]:
    """Panel -> the heading of the notebook section that shows it (``Fig. 8: variance vs number of qubits``):
    only a section about one of the paper's figures names it as the paper's, so the captions do too."""
    return {p: c.heading for c in getattr(STUDIES.get(name), "CAPTIONS", ()) for p in c.panels}


def _figure_html(out: Path, png: Path, headings: dict[str, str]) -> str:
    rel = png.relative_to(out).as_posix()
    pdf = png.with_suffix(".pdf")
    heading = headings.get(png.stem)
    title = f"{heading} ({png.stem})" if heading else png.stem
    also = f' (<a href="{html.escape(pdf.relative_to(out).as_posix())}">PDF</a>)' if pdf.exists() else ""
    return (f'<figure><a href="{html.escape(rel)}"><img src="{html.escape(rel)}" alt="{html.escape(png.stem)}" '
            f'loading="lazy"></a><figcaption>{html.escape(title)}{also}</figcaption></figure>')


def index_html(profile: str, out: Path) -> str:
    """index.html of a report folder: the verdict tally, summary.md, and per notebook its HTML report,
    executed notebook, claims and figures; only files that exist are linked (no date: same bytes)."""
    sections = []
    for s in statuses(out):
        name = s["notebook"]
        folder = out / "figures" / name
        links = [f'<a href="{f}">{label}</a>' for f, label in ((f"{name}.html", "report (HTML)"),
                 (f"{name}.ipynb", "notebook"), (f"{name}.failed.ipynb", "partial notebook (failed)"),
                 (f"figures/{name}/claims.json", "claims.json"), (f"figures/{name}/run_info.json", "run_info.json"))
                 if (out / f).exists()]
        state = ("" if s.get("ok", True) else
                 f"<p><b>{'Not in this report yet' if s.get('missing') else 'Failed'}</b>: "
                 f"{html.escape(str(s.get('error')))}</p>")
        headings = panel_headings(name)
        figures = "".join(_figure_html(out, png, headings) for png in sorted(folder.glob("*.png")))
        sections.append(f'<h2 id="{name}">{name}</h2>{state}<p>{" · ".join(links)}</p>{figures}')
    rows = every_row(out)
    counted = html.escape(count_verdicts(rows).sentence())
    robust = f" {html.escape(robustness_tally(rows))}." if any(r.get("choice") for r in rows) else ""
    contents = " · ".join(f'<a href="#{s["notebook"]}">{s["notebook"]}</a>' for s in statuses(out))
    summary = (f'<a href="{SUMMARY_HTML}">{SUMMARY_HTML}</a> (<a href="{SUMMARY}">Markdown</a>)'
               if (out / SUMMARY).exists() else f"{SUMMARY_HTML} (not written)")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">{NO_ICON}'
            f"<title>qrl-study reproduction: profile {html.escape(profile)}</title><style>{INDEX_STYLE}</style>"
            f"</head><body><h1>qrl-study reproduction: profile <code>{html.escape(profile)}</code></h1>"
            f"<p>Verdicts: {counted}.{robust} Every claim with its numbers: {summary}.</p><p>{contents}</p>"
            + "".join(sections) + "</body></html>\n")


def _read_json(path: Path):
    return json.loads(path.read_text()) if path.exists() else None
