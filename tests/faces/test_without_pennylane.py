"""The package without PennyLane (a `pip install .` without the test extra), and a light command line.

Each test runs the command in a subprocess whose ``sitecustomize`` sets ``sys.modules["pennylane"] = None``, so
that ``import pennylane`` fails there as on an install without it, in the notebook kernels papermill starts too.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BLOCK = 'import sys\nsys.modules["pennylane"] = None  # an install without the test extra\n'


@pytest.fixture(scope="module")
def blocked(tmp_path_factory) -> dict:
    """The environment of a process (and of its notebook kernels) that cannot import PennyLane."""
    site = tmp_path_factory.mktemp("no_pennylane")
    (site / "sitecustomize.py").write_text(BLOCK)
    path = os.pathsep.join([str(site), str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path}


@pytest.fixture(scope="module")
def reports(tmp_path_factory) -> Path:
    """A reports folder whose paper/digests hold the committed digests of the barren_plateau notebook, signed as
    the committed reference is."""
    from study.records import digest

    base = tmp_path_factory.mktemp("reports")
    digests, reference = base / "paper" / "digests", ROOT / "reports" / "paper" / "digests"
    digests.mkdir(parents=True)
    for key, entry in json.loads((reference / "index.json").read_text())["runs"].items():
        if "barren_plateau" in entry["notebooks"]:
            for ext in (".npz", ".json"):
                shutil.copy(reference / f"{key}{ext}", digests)
    shutil.copy(reference / "index.json", digests)
    digest.write_manifest(digests)
    return base


def study(args, env, cwd=ROOT, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "study", *map(str, args)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_pennylane_is_blocked_in_the_subprocess(blocked):
    code = "import importlib.util as u, sys\ntry:\n    import pennylane\nexcept ImportError:\n    sys.exit(7)"
    assert subprocess.run([sys.executable, "-c", code], env=blocked).returncode == 7


def test_help_loads_no_command_module(blocked):
    done = study(["--help"], blocked)
    assert done.returncode == 0, done.stderr
    assert "report" in done.stdout and "claims" in done.stdout
    code = ("import sys, study.cli; study.cli.build_parser(); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('study', 'torch', 'matplotlib', 'scipy')))")
    loaded = subprocess.run([sys.executable, "-c", code], env=blocked, capture_output=True, text=True, check=True)
    loaded = json.loads(loaded.stdout.replace("'", '"'))
    assert loaded == ["study", "study.base", "study.base.config", "study.base.paths", "study.cli"]


def test_every_command_help_answers(blocked):
    from study.cli import COMMANDS

    for name in COMMANDS:
        done = study([name, "--help"], blocked, timeout=120)
        assert done.returncode == 0, f"{name}: {done.stderr}"


def test_verify_help_names_the_default_of_study_verify():
    from study import cli, verify

    assert cli.VERIFY_EPISODES == verify.DEFAULT_EPISODES


def test_claims_from_the_reference_digests(blocked, reports):
    done = study(["claims", "params/barren_plateau.yaml", "--results", reports / "paper" / "digests"], blocked)
    assert done.returncode == 0, done.stderr
    assert "barren_plateau, profile paper: 3 verdicts" in done.stdout


def test_circuits_are_drawn_by_the_own_drawer(blocked):
    code = ("from study import notebook\nfrom study.figures import draw\nfrom study.pipeline.sweep import load_sweep\n"
            "print(draw.drawer(), notebook.circuits_note() == notebook.CIRCUITS_NOTE_OWN)\n"
            "print(len(draw.draw_circuits(load_sweep('params/entanglement.yaml', 'smoke'))))")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=blocked, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["study.figures.draw", "True", "5"]


def test_own_drawer_draws_the_gate_list():
    from study.figures.draw import _text, gate_columns
    from study.numerics.models import ModelConfig

    config = ModelConfig(family="skolik_reuploading", n_qubits=3, n_layers=1, input_dim=3,
                         observables=("Z0", "Z1"))
    columns = gate_columns(config)
    # L = 1: V_0 (RY, RZ), the CZ ring (0-1, 1-2, 2-0), the encoding RX, then the last V (RY, RZ)
    assert columns == [("RY",) * 3, ("RZ",) * 3, (0, 1), (1, 2), (2, 0), ("RX",) * 3, ("RY",) * 3, ("RZ",) * 3]
    assert _text(columns, 3).splitlines()[0] == "0: ─RY─RZ─●─────●──RX─RY─RZ─┤"


@pytest.mark.slow
def test_report_of_one_notebook(blocked, reports, tmp_path):
    """`study report` executes the notebook in a kernel that cannot import PennyLane either: it draws every figure
    and the page, and names the drawer of its circuits."""
    done = study(["report", "--reports", reports, "--notebook", "barren_plateau"], blocked, cwd=tmp_path, timeout=600)
    assert done.returncode == 0, done.stderr + done.stdout
    out = reports / "paper"
    assert "drawn by the package's own drawer `study.figures.draw`" in (out / "barren_plateau.ipynb").read_text()
    figures = {p.name for p in (out / "figures" / "barren_plateau").iterdir()}
    assert {"fig8_first_step_variance.png", "fig8_first_step_variance.pdf", "claims.json"} <= figures
    assert (out / "barren_plateau.html").exists() and "barren_plateau" in (out / "summary.md").read_text()
