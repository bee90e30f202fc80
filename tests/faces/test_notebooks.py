"""Every notebook executes headless with the smoke profile (papermill), shows its circuit, each figure under its
heading and narrative, and its claims table last, carries no progress bars or warnings, and is served entirely
from the results store its sweep filled. One smoke reproduce (a module fixture) serves every execution test."""
from __future__ import annotations

import json
import re
import shutil
import uuid
from pathlib import Path

import nbformat
import pytest

from study import notebook
from study.reproduce import available_notebooks, notebook_names, reproduce, run_sweep_first, stderr_outputs
from study.studies import study

ROOT = Path(__file__).resolve().parents[2]
VERDICTS = {"holds", "does not hold", "not enough data"}
PARAMETERS = ["profile", "overrides", "options"]  # what it computes (profile, overrides), where and how (options)


def _cells(name: str):
    return nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4).cells


def test_every_listed_notebook_exists_with_one_parameters_cell():
    assert available_notebooks(ROOT) == notebook_names()
    for name in notebook_names():
        cells = _cells(name)
        tagged = [c for c in cells if "parameters" in c.metadata.get("tags", [])]
        assert len(tagged) == 1, name
        assert not any(c.get("outputs") for c in cells if c.cell_type == "code"), f"{name} has outputs"
        assert cells[0].cell_type == "markdown", f"{name} opens on text"


def test_parameters_are_three_documented_and_parsed_by_papermill_without_a_warning(caplog):
    """papermill reads the parameters cell line by line (a comment holding '=' made it warn "Unable to parse
    line"): it must find exactly profile, overrides and options, each with its help, and warn about nothing."""
    from papermill import inspect_notebook

    for name in notebook_names():
        source = next(c.source for c in _cells(name) if "parameters" in c.metadata.get("tags", []))
        assert "../" not in source, f"{name}: a default that depends on the kernel's cwd"
        caplog.clear()
        with caplog.at_level("WARNING", logger="papermill"):
            found = inspect_notebook(str(ROOT / "notebooks" / f"{name}.ipynb"))
        assert list(found) == PARAMETERS, f"{name}: {list(found)}"
        assert all(p["help"] for p in found.values()), f"{name}: a parameter without its comment"
        assert not caplog.records, f"{name}: {[r.getMessage() for r in caplog.records]}"
        for field in notebook.RunOptions.__dataclass_fields__:
            assert field in found["options"]["help"], f"{name}: the options comment does not name {field}"


def test_every_figure_section_explains_what_to_look_for():
    """The narrative lives next to the panels, in the study module: each figure's heading, what the paper shows
    and what to look for; every panel stands under one heading, and the notebooks hold no figure text."""
    for name in notebook_names():
        s = study(name)
        assert s.CIRCUITS_HEADING.startswith("The circuit") and s.CLAIMS_HEADING.startswith("Claim"), name
        drawn = [p for c in s.CAPTIONS for p in c.panels]
        assert sorted(drawn) == sorted(s.PANELS), f"{name}: each panel under exactly one heading"
        for c in s.CAPTIONS:
            if c.heading.startswith("Fig"):
                assert c.level == 2 and len(c.shows.split()) > 10 and len(c.look.split()) > 10, f"{name}: {c.heading}"
            assert all(callable(getattr(s, table)) for table in c.tables), f"{name}: {c.tables}"
        figure_text = [c.source for c in _cells(name) if c.cell_type == "markdown" and "What to look for" in c.source]
        assert not figure_text, f"{name}: figure narrative in the notebook as well as in its study module"


def test_notebooks_are_thin_intro_parameters_and_one_show_call():
    """Each notebook holds its intro text, its parameters, one line on what follows and one study.notebook.show
    call with the three parameters: no functions, loops or study internals of its own."""
    for name in notebook_names():
        cells = _cells(name)
        code = [c.source for c in cells if c.cell_type == "code" and "parameters" not in c.metadata.get("tags", [])]
        call = f'nb = notebook.show("{name}", profile, overrides, options)'
        assert code == [f"from study import notebook\n\n{call}"], code
        text = [c.source for c in cells if c.cell_type == "markdown"]
        assert len(text) == 2 and text[0].startswith("# ") and "The cell below shows" in text[1], name


@pytest.fixture(scope="module")
def smoke_reports():
    # inside the (ignored) reports/ folder of the checkout, so parameters are relative paths as in `make reproduce`
    base = ROOT / "reports" / f".pytest-{uuid.uuid4().hex[:8]}"
    summary = reproduce("smoke", reports=base / "reports", results=base / "results", progress=False)
    yield base, summary
    shutil.rmtree(base, ignore_errors=True)


def _status(out: Path, name: str) -> dict:
    return json.loads((out / "figures" / name / "reproduce.json").read_text())


def test_smoke_reproduce_writes_notebooks_figures_claims_and_summary(smoke_reports):
    base, summary = smoke_reports
    out = base / "reports" / "smoke"
    text = summary.read_text()
    assert "0 failed" in text, text[:2000]
    for name in available_notebooks(ROOT):
        assert (out / f"{name}.ipynb").exists() and (out / f"{name}.html").exists()
        folder = out / "figures" / name
        pngs = sorted(folder.glob("*.png"))
        assert pngs, name
        for png in pngs:  # the paper's figures also as PDF; the robustness diagnostics PNG only
            assert png.stat().st_size > 1000 and png.with_suffix(".pdf").exists() == (name != "robustness")
        rows = json.loads((folder / "claims.json").read_text())
        assert rows and all(r["verdict"] in VERDICTS for r in rows)
        status = _status(out, name)
        assert status["ok"] and status["computed"] > 0, status
        assert f"## {name}" in text and f"figures/{name}/{pngs[0].name}" in text
    assert "| claim | the paper's words | numbers | verdict |" in text


def test_executed_notebooks_are_clean(smoke_reports):
    """No stderr (progress bars, warnings), one run summary, no machine paths, full claims, text first."""
    base, _ = smoke_reports
    out = base / "reports" / "smoke"
    for name in available_notebooks(ROOT):
        nb = nbformat.read(out / f"{name}.ipynb", as_version=4)
        assert stderr_outputs(out / f"{name}.ipynb") == [], name
        injected = [c.source for c in nb.cells if "injected-parameters" in c.metadata.get("tags", [])]
        assert injected and str(ROOT) not in injected[0] and "/tmp" not in injected[0], injected
        assert str(ROOT) not in (out / f"{name}.ipynb").read_text(), f"{name}: a machine path in the notebook"
        stdout = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                         if o.get("name") == "stdout")
        assert stdout.count(" cached, ") == 1, f"{name}: the run summary is printed once"
        plain = "".join(o.get("data", {}).get("text/plain", "") for c in nb.cells if c.cell_type == "code"
                        for o in c.get("outputs", []))
        for row in json.loads((out / "figures" / name / "claims.json").read_text()):
            assert row["numbers"] in plain, f"{name}: claims cell cut: {row['numbers']!r}"
        html = (out / f"{name}.html").read_text()
        assert 'data-mime-type="application/vnd.jupyter.stderr"' not in html
        assert html.index('class="jp-Cell jp-MarkdownCell') < html.index('class="jp-Cell jp-CodeCell'), name
        assert "<img" in html and "celltag_parameters" not in html, name


def test_executed_notebooks_show_circuit_figures_with_their_text_and_claims_last(smoke_reports):
    """The one show cell: the circuit heading, each figure section's heading and narrative followed by its
    figures, the claims heading, and the claims table as the last output; the HTML renders the text."""
    base, _ = smoke_reports
    out = base / "reports" / "smoke"
    for name in available_notebooks(ROOT):
        s = study(name)
        cell = next(c for c in nbformat.read(out / f"{name}.ipynb", as_version=4).cells
                    if c.cell_type == "code" and "notebook.show(" in c.source)
        shown = [o for o in cell.outputs if o.get("output_type") == "display_data"]
        texts = [o["data"]["text/markdown"] for o in shown if "text/markdown" in o["data"]]
        captions = [c for c in s.CAPTIONS  # a section whose panels have no runs here is left out
                    if not c.panels or any((out / "figures" / name / f"{p}.png").exists() for p in c.panels)]
        if name == "robustness":  # a section per kind of change the smoke profile runs, the others left out
            ran = {r.tags["pair"] for r in notebook.load(name, "smoke").runs}
            assert captions == [c for c in s.CAPTIONS if {s.VARIANT_OF[p] for p in c.panels} & ran]
        else:
            assert len(captions) > len(s.CAPTIONS) - 1, name
        assert texts == [f"## {s.CIRCUITS_HEADING}\n\n{notebook.CIRCUITS_NOTE}", *(c.markdown() for c in captions),
                         f"## {s.CLAIMS_HEADING}\n\n{notebook.CLAIMS_NOTE}"], name
        kinds = ["|" if "text/markdown" in o["data"] else "p" if "image/png" in o["data"] else "o" for o in shown]
        sections = "".join(kinds).split("|")[1:]  # what stands under each heading: p a figure, o a table
        for caption, drawn in zip(captions, sections[1:]):
            assert ("p" in drawn) == bool(caption.panels), f"{name}: {caption.heading}: {drawn!r}"
            assert drawn.count("o") == len(caption.tables), f"{name}: {caption.heading}: tables"
        last = cell.outputs[-1]
        assert last is shown[-1] and "text/markdown" not in last["data"], f"{name}: the claims table is not last"
        for row in json.loads((out / "figures" / name / "claims.json").read_text()):
            assert row["numbers"] in last["data"]["text/plain"], f"{name}: claims row missing: {row['numbers']!r}"
        html = (out / f"{name}.html").read_text()
        assert html.count("<strong>What the paper shows.</strong>") == sum(bool(c.shows) for c in captions), name
        for heading in (s.CIRCUITS_HEADING, *(c.heading for c in captions), s.CLAIMS_HEADING):
            rendered = rf"<h[23] id=[^>]*>{re.escape(heading)}<a class=\"anchor-link\""
            assert re.search(rendered, html), f"{name}: heading {heading!r} not rendered"


def test_every_execution_is_served_from_the_store_its_sweep_filled(smoke_reports):
    """reproduce runs each sweep in the terminal first: the notebook then computes nothing, and running the
    sweeps again (what a second execution starts with) finds every run stored."""
    base, _ = smoke_reports
    out = base / "reports" / "smoke"
    for name in available_notebooks(ROOT):
        status = _status(out, name)
        info = json.loads((out / "figures" / name / "run_info.json").read_text())
        infos = info if isinstance(info, list) else [info]
        assert sum(i["computed"] for i in infos) == 0 and sum(i["cached"] for i in infos) == status["runs"], name
        again = run_sweep_first(ROOT, name, "smoke", "cpu", None, base / "results", progress=False)
        assert again["computed"] == 0 and again["cached"] == again["runs"] == status["runs"] > 0, (name, again)


def test_kernel_start_up_notices_stay_out_of_the_terminal(tmp_path, capfd):
    import nbformat

    from study.reproduce import execute_notebook

    (tmp_path / "notebooks").mkdir()
    cell = nbformat.v4.new_code_cell("x = 1", metadata={"tags": ["parameters"]})
    meta = {"kernelspec": {"name": "python3", "language": "python", "display_name": "Python 3"},
            "language_info": {"name": "python"}}
    nbformat.write(nbformat.v4.new_notebook(cells=[cell, nbformat.v4.new_code_cell("print(x + 1)")], metadata=meta),
                   tmp_path / "notebooks" / "tiny.ipynb")
    execute_notebook(tmp_path, "tiny", tmp_path / "out", {"x": 2})
    err = capfd.readouterr().err
    assert "running over TCP" not in err and "IPKernelApp" not in err, err
    out = nbformat.read(tmp_path / "out" / "tiny.ipynb", 4)
    assert out.cells[-1].outputs[0]["text"] == "3\n"


def test_percent_twins_hold_the_same_cells_as_their_notebooks():
    import jupytext

    for name in available_notebooks(ROOT):
        nb, twin = (jupytext.read(ROOT / "notebooks" / f"{name}{ext}") for ext in (".ipynb", ".py"))
        assert nb.metadata["jupytext"]["formats"] == "ipynb,py:percent", name
        cells = lambda book: [(c.cell_type, c.source, c.metadata.get("tags", [])) for c in book.cells]  # noqa: E731
        assert cells(twin) == cells(nb), f"notebooks/{name}.py differs from its .ipynb: run make sync"
