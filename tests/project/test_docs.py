"""Every docs/ reference in code, notebooks, params and the README resolves to a file and anchor in the repository."""
from __future__ import annotations

import html
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
REF = re.compile(r"docs/([A-Za-z0-9_]+\.md)(#[a-z0-9-]+)?")
SOURCES = ("src", "tests", "notebooks", "params", "benchmarks", "docs")


def _files():
    yield ROOT / "README.md"
    for top in SOURCES:
        for path in (ROOT / top).rglob("*"):
            if path.suffix in {".py", ".ipynb", ".yaml", ".md"} and path.is_file():
                yield path


def test_every_docs_reference_resolves():
    refs = {(path, m.group(1), m.group(2)) for path in _files() for m in REF.finditer(path.read_text())}
    assert refs, "no docs/ references found: the pattern is wrong"
    broken = []
    for path, name, anchor in refs:
        doc = ROOT / "docs" / name
        if not doc.exists() or (anchor and f'id="{anchor[1:]}"' not in doc.read_text()):
            broken.append(f"{path.relative_to(ROOT)}: docs/{name}{anchor or ''}")
    assert not broken, broken


def test_no_reference_to_a_spec_outside_the_repository():
    stale = [str(p.relative_to(ROOT)) for p in _files() if re.search(r"\bSPEC S\d", p.read_text())]
    assert not stale, stale


def _anchors(page: Path) -> set[str]:
    """The anchors of a Markdown page: explicit ids and GitHub's heading slugs."""
    text = page.read_text()
    slugs = {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-")
             for h in re.findall(r"^#+ (.+)$", text, flags=re.M)}
    return slugs | set(re.findall(r'id="([^"]+)"', text))


def test_every_relative_link_of_the_readme_the_docs_and_the_reference_resolves():
    link = re.compile(r"\]\(([^)\s#]*)(#[^)\s]*)?\)")
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
             ROOT / "reports" / "paper" / "summary.md", ROOT / "reports" / "paper" / "run_info.md"]
    assert all(page.exists() for page in pages)
    links = [(page, m.group(1), m.group(2)) for page in pages for m in link.finditer(page.read_text())]
    assert any(anchor for _, _, anchor in links), "no anchored links found: the pattern is wrong"
    broken = []
    for page, target, anchor in links:
        if "://" in target or target.startswith("mailto:"):
            continue
        path = (page.parent / target) if target else page
        if not path.exists():
            broken.append(f"{page.relative_to(ROOT)}: {target}")
        elif anchor and path.suffix == ".md" and anchor[1:] not in _anchors(path):
            broken.append(f"{page.relative_to(ROOT)}: {target}{anchor}")
    assert not broken, broken


def test_one_tally_everywhere():
    """README (first screen and counts), summary.md, index.html and the terminal print the one tally of the
    committed reference (claims_table.tally: the paper's rows, the extension apart, robustness never added)."""
    from study.judging.claims_table import tally
    from study.reproduce import tally as terminal

    paper = ROOT / "reports" / "paper"
    rows = [r for path in sorted((paper / "figures").glob("*/claims.json")) for r in json.loads(path.read_text())]
    sentence = tally(rows).sentence()
    assert tally(rows).rows == sum(not r.get("choice") and not r.get("extension") for r in rows)
    readme = (ROOT / "README.md").read_text()
    first = re.search(r"<!-- tally -->(.*?)<!-- /tally -->", readme, flags=re.S)
    assert first and " ".join(first.group(1).split()) == sentence
    assert readme.index("<!-- tally -->") < 1500, "the tally is on the first screen"
    places = {"README counts": " ".join(readme.split()), "summary.md": (paper / "summary.md").read_text(),
              "index.html": html.unescape((paper / "index.html").read_text()), "terminal": terminal(paper)}
    for where, text in places.items():
        found = re.findall(r"\d+ of \d+ verdicts on the paper's sentences[^.(;]*", text)
        assert found and {f.strip().rstrip(";") for f in found} == {sentence.split(";")[0]}, where
        assert sentence in " ".join(text.split()), where
    # study claims prints the same words for one notebook's rows
    import contextlib
    import io

    from study.cli import main
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["claims", str(ROOT / "params" / "target_period.yaml"), "--results", str(paper / "digests")]) == 0
    own = json.loads((paper / "figures" / "target_period" / "claims.json").read_text())
    assert f"verdicts: {tally(own).sentence()}" in out.getvalue().splitlines()
