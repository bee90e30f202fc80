"""The README's claims table and counts are generated from the committed reports/paper claims.json files
(study.claims_table); the committed README must equal that rendering."""
from __future__ import annotations

import json
from pathlib import Path

from study.claims_table import MARKERS, readme_blocks, render_readme
from study.reproduce import notebook_names

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "reports" / "paper"


def test_committed_readme_matches_the_committed_claims():
    text = (ROOT / "README.md").read_text()
    for begin, end in MARKERS.values():
        assert text.count(begin) == 1 and text.count(end) == 1, f"README needs one {begin} ... {end} block"
    rendered = render_readme(text, readme_blocks(PAPER, notebook_names()))
    assert rendered == text, "README claims block is stale: run `make report` (python -m study report --profile paper)"


def test_blocks_render_wherever_the_markers_stand(tmp_path):
    row = {"claim": "3. Re-uploading [Acrobot-v1]", "paper": "\u201cmost models\u201d (Sec. 4.3)", "numbers": "a | b",
           "verdict": "holds", "verdict_label": "holds (97%)", "notes": "flips at NOISE_Z >= 2.5", "sensitive": True}
    ext = {**row, "claim": "4. Shape (extension)", "extension": True, "sensitive": False, "verdict": "does not hold"}
    folder = tmp_path / "figures" / "scaling_ablation"
    folder.mkdir(parents=True)
    (folder / "claims.json").write_text(json.dumps([row, ext]))
    blocks = readme_blocks(tmp_path, ["scaling_ablation"])
    assert "a / b" in blocks["table"] and "**holds (97%)** **sensitive**; flips at NOISE_Z >= 2.5" in blocks["table"]
    assert blocks["table"].index("extension, not the paper's claim") > blocks["table"].index("Re-uploading")
    assert "Of the 1 rows" in blocks["counts"] and "1 hold" in blocks["counts"] and "1 of them are **sensitive**" \
        in blocks["counts"] and "1 more rows are this package's extension" in blocks["counts"]
    (t_begin, t_end), (c_begin, c_end) = MARKERS["table"], MARKERS["counts"]
    doc = (f"# Title\n\n{c_begin}\nOLD-COUNTS\n{c_end}\n\nmoved text\n\n## Later\n{t_begin}\nSTALE-TABLE\n"
           f"{t_end}\ntail\n")
    out = render_readme(doc, blocks)
    assert "STALE-TABLE" not in out and "OLD-COUNTS" not in out and out.endswith("tail\n") and "moved text" in out
    assert out.index(t_begin) < out.index("Re-uploading") < out.index(t_end)
    assert render_readme(out, blocks) == out and render_readme("no markers\n", blocks) == "no markers\n"
    first = render_readme("At the paper's settings, <!-- tally -->old<!-- /tally -->; more", blocks)
    assert first == "At the paper's settings, <!-- tally -->1 of 2 verdicts hold, 1 do not hold, 0 have not " \
        "enough data<!-- /tally -->; more"
