"""`study report` is byte-reproducible: redrawing from the same digests writes the same bytes (no dates in
the notebooks, HTML, PDFs or summary; floats at a fixed precision; run times only in the untracked
run_times.json), and every local link of the generated HTML (index.html, the notebook exports) resolves."""
from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
import uuid
from html.parser import HTMLParser
from pathlib import Path

import pytest

from study.notebook import fixed_precision
from study.pages import SUMMARY_HTML, page_problems
from study.records import digest
from study.report import report
from study.reproduce import INDEX, RUN_TIMES

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT / "reports" / "paper"
NOTEBOOK = "barren_plateau"  # the quickest notebook to execute: two digests
OLD_NAME = "fig9_variance"  # its figure's name before the paper's numbering


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.links += [v for k, v in attrs if k in ("href", "src") and v]


def local_links(page: Path) -> list[str]:
    """The href and src targets of an HTML page that point at files (no scheme, data URI or bare anchor)."""
    parser = _Links()
    parser.feed(page.read_text())
    return [link.split("#")[0] for link in parser.links
            if not re.match(r"^[a-z][a-z0-9+.-]*:", link) and not link.startswith("#")]


def broken_links(folder: Path) -> list[str]:
    return [f"{page.name}: {link}" for page in sorted(folder.glob("*.html")) for link in local_links(page)
            if not (page.parent / link).exists()]


@pytest.fixture(scope="module")
def twice():
    """A paper report of one notebook from the committed digests, redrawn twice in the same folder:
    (folder, bytes after the first, bytes after the second, modification times after each)."""
    base = ROOT / "reports" / f".pytest-{uuid.uuid4().hex[:8]}"  # in the checkout: parameters as in make report
    digests = base / "paper" / "digests"
    digests.mkdir(parents=True)
    index = json.loads((REFERENCE / "digests" / "index.json").read_text())
    for key, entry in index["runs"].items():
        if NOTEBOOK in entry["notebooks"]:
            for ext in (".npz", ".json"):
                shutil.copy(REFERENCE / "digests" / f"{key}{ext}", digests)
    shutil.copy(REFERENCE / "digests" / "index.json", digests)
    digest.write_manifest(digests)  # the copy signed as the committed reference is
    stale = base / "paper" / "figures" / NOTEBOOK / f"{OLD_NAME}.png"  # a panel of an older version
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"old")
    snapshots = []
    for _ in range(2):
        report("paper", reports=base, notebooks=[NOTEBOOK], progress=False)
        files = sorted(p for p in (base / "paper").rglob("*") if p.is_file() and "digests" not in p.parts)
        snapshots.append({p.relative_to(base): (p.read_bytes(), p.stat().st_mtime_ns) for p in files})
    yield base / "paper", snapshots
    shutil.rmtree(base, ignore_errors=True)


def test_report_twice_writes_the_same_bytes(twice):
    out, (first, second) = twice
    assert set(first) == set(second)
    written = [p for p in first if p.suffix in (".ipynb", ".html", ".pdf", ".png", ".json", ".md")]
    assert len(written) >= 9, sorted(map(str, first))  # notebook, HTML, index, summary, figure, claims, ...
    assert all(second[p][1] != first[p][1] for p in written if p.name != RUN_TIMES), "every file is rewritten"
    differ = [str(p) for p in first if p.name != RUN_TIMES and first[p][0] != second[p][0]]
    assert not differ, differ
    assert set(json.loads((out / RUN_TIMES).read_text())) == {NOTEBOOK}, "the run time is kept, untracked"


def test_a_figure_the_notebook_no_longer_draws_is_removed(twice):
    out, (first, _) = twice
    assert not (out / "figures" / NOTEBOOK / f"{OLD_NAME}.png").exists()
    assert any(p.name.startswith("fig8_") and p.suffix == ".png" for p in first)


def test_nothing_dated_in_the_report(twice):
    out, (first, _) = twice
    dated = re.compile(rb"(20\d\d-\d\d-\d\dT\d\d:\d\d|CreationDate|ModDate|\"duration\"|start_time|end_time)")
    found = [str(p) for p, (data, _) in first.items() if p.name != RUN_TIMES and dated.search(data)]
    assert not found, found
    nb = json.loads((out / f"{NOTEBOOK}.ipynb").read_text())
    assert any(c.get("id") == "injected-parameters" for c in nb["cells"])


def test_printed_text_is_one_output_however_the_kernel_split_it(tmp_path):
    import nbformat

    from study.reproduce import _clean_notebook

    out = [nbformat.v4.new_output("stream", name="stdout", text=t) for t in ("a\n", "b\n")]
    out += [nbformat.v4.new_output("stream", name="stderr", text="c\n"),
            nbformat.v4.new_output("stream", name="stdout", text="d\n")]
    cell = nbformat.v4.new_code_cell("print('a'); print('b')", outputs=out, execution_count=1)
    path = tmp_path / "x.ipynb"
    nbformat.write(nbformat.v4.new_notebook(cells=[cell]), path)
    _clean_notebook(path, path, tmp_path)
    got = [(o["name"], o["text"]) for o in nbformat.read(path, 4).cells[0].outputs]
    assert got == [("stdout", "a\nb\n"), ("stderr", "c\n"), ("stdout", "d\n")]


def test_run_times_are_untracked():
    ignored = subprocess.run(["git", "check-ignore", "-q", str(REFERENCE / RUN_TIMES)], cwd=ROOT)
    assert ignored.returncode == 0, "reports/paper/run_times.json must be git-ignored"


def test_floats_are_written_at_a_fixed_precision():
    import numpy as np

    got = fixed_precision({"a": [0.1 + 0.2, np.float32(1 / 3)], "b": np.array([2 / 3, 1e-20 / 3]), "n": np.int64(4),
                           "s": "x", "t": np.bool_(True)})
    assert got == {"a": [0.3, 0.333333], "b": [0.666667, 3.33333e-21], "n": 4, "s": "x", "t": True}
    assert json.dumps(got) == json.dumps(fixed_precision(got)), "rounding twice changes nothing"


def test_every_local_link_of_the_generated_html_resolves(twice):
    out, _ = twice
    index = (out / INDEX).read_text()
    assert f'href="{NOTEBOOK}.html"' in index and "summary.md" in index and f"figures/{NOTEBOOK}/" in index
    assert local_links(out / INDEX) and not broken_links(out)


def test_every_local_link_of_the_committed_reference_resolves():
    assert (REFERENCE / INDEX).exists(), "reports/paper/index.html: make report PROFILE=paper writes it"
    pages = sorted(REFERENCE.glob("*.html"))
    assert len(pages) >= 7 and not broken_links(REFERENCE), broken_links(REFERENCE)
    linked = set(local_links(REFERENCE / INDEX))
    for page in pages:
        if page.name != INDEX:
            assert page.name in linked, f"index.html does not link {page.name}"
    figures = {p.relative_to(REFERENCE).as_posix() for p in (REFERENCE / "figures").rglob("*.png")}
    assert figures and figures <= linked, figures - linked


# --------------------------------------------------------------------------- pages that link up, offline


def test_every_generated_page_has_its_title_a_back_link_utf8_and_no_network_script(twice):
    out, (first, _) = twice
    assert {INDEX, SUMMARY_HTML, f"{NOTEBOOK}.html"} <= {p.name for p in out.glob("*.html")}
    assert page_problems(out) == []
    page = (out / f"{NOTEBOOK}.html").read_text()
    assert f"<title>{NOTEBOOK}" in page and 'href="index.html"' in page and "cdnjs" not in page
    assert "<script src=" not in page, "no script is loaded, local or not: the page needs none"
    assert all('rel="icon"' in p.read_text() and 'href="data:,"' in p.read_text() for p in out.glob("*.html")), \
        "no favicon request either"
    sheet = (out / "notebook.css").read_text()
    assert ":not(.jp-RenderedMarkdown).jp-RenderedHTMLCommon td" in sheet  # JupyterLab's: right-aligned
    lab, style = page.index('href="notebook.css"'), page.rindex(".jp-RenderedHTMLCommon td,")
    assert "text-align:left !important" in page[style:] and style > lab, \
        "claims tables left-aligned: the page's rule comes after JupyterLab's style sheet and wins"


def test_the_page_shows_every_parameter_the_call_uses(twice):
    out, _ = twice
    import nbformat

    nb = nbformat.read(out / f"{NOTEBOOK}.ipynb", as_version=4)
    injected = next(c.source for c in nb.cells if "injected-parameters" in c.metadata.get("tags", []))
    assert all(f"{name} = " in injected for name in ("profile", "overrides", "options")), injected
    page = re.sub(r"<[^>]+>", "", (out / f"{NOTEBOOK}.html").read_text())
    assert "overrides = {}" in page and f'notebook.show("{NOTEBOOK}", profile, overrides, options)' in page.replace(
        "&quot;", '"')


def test_summary_html_is_the_summary_in_utf8_linked_from_the_index(twice):
    out, _ = twice
    page = (out / SUMMARY_HTML).read_text(encoding="utf-8")
    assert '<meta charset="utf-8">' in page and "<table>" in page and 'href="index.html"' in page
    assert f'<img src="figures/{NOTEBOOK}/' in page, "its figures, as in summary.md"
    quote = next(r["quote"] for r in json.loads((out / "figures" / NOTEBOOK / "claims.json").read_text())
                 if r.get("quote"))
    assert "“" in page and html.escape(quote, quote=False)[:40] in page, "the paper's words, curly quotes intact"
    assert f'href="{SUMMARY_HTML}"' in (out / INDEX).read_text()


def test_figures_are_linked_from_the_page_not_embedded_again(twice):
    out, _ = twice
    page = (out / f"{NOTEBOOK}.html").read_text()
    saved = sorted((out / "figures" / NOTEBOOK).glob("*.png"))
    assert saved and all(f'src="figures/{NOTEBOOK}/{p.name}"' in page for p in saved)
    from PIL import Image

    assert all(Image.open(p).mode == "P" for p in saved), "palette PNGs"


def test_index_captions_name_only_the_papers_figures_as_the_papers():
    from study.reproduce import panel_headings

    headings = panel_headings("entanglement")
    assert headings["fig7_uqc_returns"].startswith("Fig. 7")
    assert not headings["fig7_uqc_gradients"].startswith("Fig."), "the paper has no gradient panel in Fig. 7"
    assert all(not h.startswith("Fig.") for h in panel_headings("robustness").values())


def test_a_page_with_a_cdn_script_no_title_or_back_link_is_named(tmp_path):
    (tmp_path / "x.html").write_text('<html><head><title>Notebook</title>'
                                     '<script src="https://cdn.example/require.js"></script></head><body></body></html>')
    got = page_problems(tmp_path)
    assert len(got) == 4 and all(g.startswith("x.html: ") for g in got), got


def test_a_page_linking_a_missing_style_sheet_is_named(tmp_path):
    page = ('<html><head><meta charset="utf-8"><title>x</title><link rel="stylesheet" href="notebook.css"></head>'
            '<body><a href="index.html">index</a></body></html>')
    (tmp_path / "x.html").write_text(page)
    assert page_problems(tmp_path) == ["x.html: links notebook.css, which is not in " + tmp_path.name + "/"]
    (tmp_path / "notebook.css").write_text("body{}")
    assert page_problems(tmp_path) == []


def test_notebook_pages_share_one_style_sheet():
    """Every notebook page links notebook.css instead of carrying the lab style sheet (a quarter MB) itself."""
    pages_ = [p for p in REFERENCE.glob("*.html") if p.with_suffix(".ipynb").exists()]
    assert len(pages_) >= 7 and (REFERENCE / "notebook.css").stat().st_size > 100_000
    for page in pages_:
        text = page.read_text(encoding="utf-8")
        assert '<link rel="stylesheet" href="notebook.css">' in text, page.name
        assert ":not(.jp-RenderedMarkdown).jp-RenderedHTMLCommon td" not in text, page.name  # not a second copy


def test_the_committed_reference_pages_link_up_offline():
    """Every page of reports/paper: charset, title, back link, no network script, at most 2 MB."""
    assert page_problems(REFERENCE) == []
    assert (REFERENCE / SUMMARY_HTML).exists()


def test_the_weight_check_names_what_is_over_budget(tmp_path, monkeypatch):
    from study import pages

    (tmp_path / "digests").mkdir()
    (tmp_path / "digests" / "a.npz").write_bytes(b"x" * 300)
    (tmp_path / "big.ipynb").write_bytes(b"x" * 200)
    (tmp_path / "small.html").write_bytes(b"x" * 10)
    assert pages.weight(tmp_path) == {"digests": 300, "figures": 0, "pages": 10, "notebooks": 200, "other": 0,
                                      "total": 510}
    monkeypatch.setattr(pages, "REPORT_BYTES", 500)  # the whole folder, digests included, is 510 bytes
    monkeypatch.setattr(pages, "PAGE_BYTES", 100)
    got = pages.weight_problems(tmp_path)
    assert len(got) == 2 and "0.0 MB, over 0 MB (digests 0.0" in got[0] and got[1].startswith("big.ipynb: "), got
    monkeypatch.setattr(pages, "REPORT_BYTES", 510)
    assert len(pages.weight_problems(tmp_path)) == 1


def test_the_committed_reference_is_within_its_weight_budget():
    """reports/paper at most 60 MB, digests included, and no HTML page or executed notebook over 2 MB."""
    from study.pages import weight_problems

    assert weight_problems(REFERENCE) == []


def test_a_saved_figure_is_shown_light_and_names_its_file(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from IPython.core.formatters import DisplayFormatter
    from PIL import Image

    from study import notebook
    from study.figures import plots

    fig = plt.figure(figsize=(6, 3))
    plt.plot([1, 2, 3])
    plots.save(fig, tmp_path, "fig1_x")
    data, meta = DisplayFormatter().format(notebook._shown_image(fig))
    plain = plt.figure(figsize=(6, 3))
    _, plain_meta = DisplayFormatter().format(notebook._shown_image(plain))
    plt.close("all")
    assert meta["image/png"]["figure"] == "fig1_x.png" and "figure" not in plain_meta["image/png"]
    import base64
    import io

    shown = Image.open(io.BytesIO(base64.b64decode(data["image/png"])))
    saved = Image.open(tmp_path / "fig1_x.png")
    assert shown.mode == saved.mode == "P" and meta["image/png"]["width"] == shown.width < saved.width
