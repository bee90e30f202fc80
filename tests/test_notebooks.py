"""Every notebook executes headless with the smoke profile (papermill), draws its figures and
claims table, and a second execution is served entirely from the results store."""
from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest

from study.reproduce import NOTEBOOKS, available_notebooks, reproduce

ROOT = Path(__file__).resolve().parents[1]
VERDICTS = {"holds", "does not hold", "not enough data"}


def test_every_listed_notebook_exists_with_one_parameters_cell():
    assert available_notebooks(ROOT) == list(NOTEBOOKS)
    for name in NOTEBOOKS:
        nb = nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4)
        tagged = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
        assert len(tagged) == 1, name
        assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), f"{name} has outputs"


@pytest.fixture(scope="module")
def smoke_reports(tmp_path_factory):
    base = tmp_path_factory.mktemp("reproduce")
    summary = reproduce("smoke", reports=base / "reports", results=base / "results", progress=False)
    return base, summary


def test_smoke_reproduce_writes_notebooks_figures_claims_and_summary(smoke_reports):
    base, summary = smoke_reports
    out = base / "reports" / "smoke"
    text = summary.read_text()
    for name in available_notebooks(ROOT):
        assert (out / f"{name}.ipynb").exists() and (out / f"{name}.html").exists()
        folder = out / "figures" / name
        pngs = sorted(folder.glob("*.png"))
        assert pngs, name
        for png in pngs:
            assert png.stat().st_size > 1000 and png.with_suffix(".pdf").exists()
        rows = json.loads((folder / "claims.json").read_text())
        assert rows and all(r["verdict"] in VERDICTS for r in rows)
        info = json.loads((folder / "run_info.json").read_text())
        infos = info if isinstance(info, list) else [info]
        assert sum(i["computed"] for i in infos) > 0
        assert f"## {name}" in text and f"figures/{name}/{pngs[0].name}" in text
    assert "| claim | numbers | verdict |" in text


def test_second_execution_is_served_from_the_store(smoke_reports):
    base, _ = smoke_reports
    reproduce("smoke", reports=base / "again", results=base / "results", progress=False)
    for name in available_notebooks(ROOT):
        info = json.loads((base / "again" / "smoke" / "figures" / name / "run_info.json").read_text())
        infos = info if isinstance(info, list) else [info]
        assert sum(i["computed"] for i in infos) == 0, name
        assert sum(i["cached"] for i in infos) == sum(i["runs"] for i in infos) > 0
