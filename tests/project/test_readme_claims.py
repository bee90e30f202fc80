"""The README's claims table and counts are generated from the committed reports/paper claims.json files
(study.judging.claims_table); the committed README must equal that rendering."""
from __future__ import annotations

import json
from pathlib import Path

from study.judging.claims_table import MARKERS, readme_blocks, render_readme
from study.reproduce import notebook_names

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "reports" / "paper"


def test_committed_readme_matches_the_committed_claims():
    text = (ROOT / "README.md").read_text()
    for begin, end in MARKERS.values():
        assert text.count(begin) == 1 and text.count(end) == 1, f"README needs one {begin} ... {end} block"
    rendered = render_readme(text, readme_blocks(PAPER, notebook_names()))
    assert rendered == text, "README claims block is stale: run `make report` (python -m study report --profile paper)"


def test_blocks_render_wherever_the_markers_stand(tmp_path):
    row = {"claim": "3. Re-uploading [Acrobot-v1]", "id": "3", "part": "Re-uploading", "env": "Acrobot-v1",
           "paper": "\u201cmost models\u201d (Sec. 4.3)", "numbers": "a | b", "verdict": "holds",
           "verdict_label": "holds (97%)", "notes": "flips at NOISE_Z >= 2.5", "sensitive": True, "details": {}}
    ext = {**row, "claim": "4. Shape (extension)", "id": "4", "part": "Shape (extension)", "extension": True,
           "sensitive": False, "verdict": "does not hold", "verdict_label": "does not hold (60%)"}
    left = {**row, "verdict": "not enough data", "verdict_label": "not enough data", "sensitive": False,
            "details": {"left_out": ["x"]}}
    folder = tmp_path / "figures" / "scaling_ablation"
    folder.mkdir(parents=True)
    (folder / "claims.json").write_text(json.dumps([row, left, ext]))
    blocks = readme_blocks(tmp_path, ["scaling_ablation"])
    lines = blocks["matrix"].splitlines()
    assert lines[0] == "| claim | Acrobot-v1 |" and len(lines) == 3  # one line per part; the extension apart
    assert lines[2] == ("| 3. Re-uploading | [holds (97%)](reports/paper/summary.md#scaling_ablation) "
                        "(1 pairs left out) |")
    assert blocks["counts"] == ("1 of 2 verdicts on the paper's sentences hold, 0 do not hold, 1 have not enough "
                                "data; 1 more rows are this package's extension (1 does not hold). 1 of the 2 are "
                                "**sensitive** (their verdict flips inside a threshold's documented range).")
    (m_begin, m_end), (c_begin, c_end) = MARKERS["matrix"], MARKERS["counts"]
    doc = (f"# Title\n\n{c_begin}\nOLD-COUNTS\n{c_end}\n\nmoved text\n\n## Later\n{m_begin}\nSTALE\n"
           f"{m_end}\ntail\n")
    out = render_readme(doc, blocks)
    assert "STALE" not in out and "OLD-COUNTS" not in out and out.endswith("tail\n") and "moved text" in out
    assert out.index(m_begin) < out.index("Re-uploading") < out.index(m_end)
    assert render_readme(out, blocks) == out and render_readme("no markers\n", blocks) == "no markers\n"
    first = render_readme("At the paper's settings: <!-- tally -->old<!-- /tally -->; more", blocks)
    assert first == ("At the paper's settings: <!-- tally -->1 of 2 verdicts on the paper's sentences hold, 0 do not "
                     "hold, 1 have not enough data; 1 more rows are this package's extension (1 does not hold)"
                     "<!-- /tally -->; more")


def test_readme_fits_a_screen_or_two():
    """About 150 lines and under 15 KB, with the tally and the verdict matrix in its first 40 lines."""
    text = (ROOT / "README.md").read_text()
    lines = text.splitlines()
    assert len(lines) <= 150 and len(text.encode()) < 15_000
    head = "\n".join(lines[:40])
    assert "<!-- tally -->" in head and MARKERS["matrix"][0] in head and MARKERS["matrix"][1] in head
