"""Every docs/ reference in code, notebooks, params and the README resolves to a file and anchor in the repository."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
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


def test_every_relative_link_of_the_readme_and_the_reference_resolves():
    link = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")
    pages = [ROOT / "README.md", ROOT / "reports" / "paper" / "summary.md", ROOT / "reports" / "paper" / "run_info.md"]
    targets = [(page, m.group(1)) for page in pages if page.exists() for m in link.finditer(page.read_text())]
    assert targets, "no links found: the pattern is wrong"
    broken = [f"{page.relative_to(ROOT)}: {t}" for page, t in targets
              if "://" not in t and not t.startswith("mailto:") and not (page.parent / t).exists()]
    assert not broken, broken
