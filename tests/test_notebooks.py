"""Every notebook executes headless with the smoke profile (papermill), draws its figures and claims table,
carries no progress bars or warnings, and a second execution is served entirely from the results store."""
from __future__ import annotations

import json
import shutil
import uuid
from pathlib import Path

import nbformat
import pytest

from study.reproduce import available_notebooks, notebook_names, reproduce, stderr_outputs

ROOT = Path(__file__).resolve().parents[1]
VERDICTS = {"holds", "does not hold", "not enough data"}
PARAMETERS = ("profile", "stored_only", "overrides", "results_dir", "figures_dir")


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


def test_parameters_are_documented_and_resolve_from_the_project_root():
    for name in notebook_names():
        source = next(c.source for c in _cells(name) if "parameters" in c.metadata.get("tags", []))
        for p in PARAMETERS:
            assert f"\n{p} = " in f"\n{source}", f"{name}: parameter {p} missing"
        assert "../" not in source, f"{name}: a default that depends on the kernel's cwd"


def test_every_figure_section_explains_what_to_look_for():
    for name in notebook_names():
        cells = _cells(name)
        for c in cells:
            if c.cell_type == "markdown" and c.source.startswith("## Fig"):
                assert len(c.source.split()) > 25, f"{name}: bare figure heading {c.source.splitlines()[0]!r}"
        assert any("draw_circuit" in c.source for c in cells if c.cell_type == "code"), f"{name}: no circuit"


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
        for png in pngs:
            assert png.stat().st_size > 1000 and png.with_suffix(".pdf").exists()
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


def test_second_execution_is_served_from_the_store(smoke_reports):
    base, _ = smoke_reports
    reproduce("smoke", reports=base / "again", results=base / "results", progress=False)
    for name in available_notebooks(ROOT):
        status = _status(base / "again" / "smoke", name)
        assert status["ok"] and status["computed"] == 0 and status["cached"] == status["runs"] > 0, status
        info = json.loads((base / "again" / "smoke" / "figures" / name / "run_info.json").read_text())
        infos = info if isinstance(info, list) else [info]
        assert sum(i["computed"] for i in infos) == 0, name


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
