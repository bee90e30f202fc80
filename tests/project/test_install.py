"""What `pip install` puts next to params/: every file the reference's manifest signs, so that an installed
reference is checked (and drawn) as a checkout's is (pyproject's data-files; docs/store.md#the-reference)."""
from __future__ import annotations

import fnmatch
import json
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_data_files_install_every_file_the_manifest_signs():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["data-files"]
    patterns = [p for globs in data.values() for p in globs]
    digests = ROOT / "reports" / "paper" / "digests"
    manifest = json.loads((digests / "manifest.json").read_text())
    signed = [f"reports/paper/{name}" for name in manifest["files"]]
    signed += [f"reports/paper/digests/{key}{ext}" for key in manifest["digests"] for ext in (".npz", ".json")]
    missing = [f for f in signed if not any(fnmatch.fnmatch(f, p) for p in patterns)]
    assert not missing, f"not installed by pyproject's data-files: {missing[:3]}"
