"""First contact: a portable install, a Makefile that explains itself, honest labels, `study ls`, and
summaries that survive failures and partial runs (no training here; the smoke notebooks are in
test_notebooks.py)."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path
from types import SimpleNamespace as NS

import nbformat
import numpy as np
import pytest

from study import notebook
from study.base import paths
from study.cli import main
from study.figures import plots
from study.pipeline.sweep import load_sweep
from study.pipeline.sweep_file import SweepError
from study.records import digest
from study.records.store import DQN_ARRAYS
from study.reproduce import reproduce, summary_markdown

ROOT = Path(__file__).resolve().parents[2]
FAKE_DQN = {name: np.zeros((2, 3)) for name in DQN_ARRAYS}  # a stored dqn run holds every one of these arrays


# --------------------------------------------------------------------------- install


def test_lock_pins_a_plain_torch_and_every_package_once():
    pins = [line for line in (ROOT / "environment.lock").read_text().splitlines() if line and line[0] != "#"]
    names = [p.split("==")[0].lower() for p in pins]
    assert all("==" in p and "+" not in p for p in pins), "a local version (+cpu) exists on one index only"
    assert "torch==2.13.0" in pins and "ruff" in names
    assert len(names) == len(set(names))


def test_pyproject_names_everything_reproduce_imports():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    deps = {re.split(r"[\[<>=]", d)[0].lower() for d in meta["project"]["dependencies"]}
    assert {"torch", "pandas", "papermill", "nbformat", "nbconvert", "ipykernel", "dask", "gymnasium"} <= deps
    assert "pennylane" in " ".join(meta["project"]["optional-dependencies"]["test"])
    shared = meta["tool"]["setuptools"]["data-files"]
    assert shared["share/qrl-study/params"] == ["params/*.yaml"]
    assert meta["tool"]["ruff"]["line-length"] == 120


def test_license_citation_changelog_and_the_paper_named():
    assert "MIT License" in (ROOT / "LICENSE").read_text()
    cff = (ROOT / "CITATION.cff").read_text()
    assert "2401.11555" in cff and "preferred-citation" in cff
    assert (ROOT / "CHANGELOG.md").exists()
    readme = (ROOT / "README.md").read_text()
    assert "arxiv.org/abs/2401.11555" in readme and "2024" in readme


def test_project_root_falls_back_to_the_installed_copy(tmp_path, monkeypatch):
    share = tmp_path / "prefix" / "share" / "qrl-study"
    (share / "params").mkdir(parents=True)
    elsewhere = tmp_path / "work"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    monkeypatch.setattr(paths, "_checkout", lambda: None)
    monkeypatch.setattr(sys, "prefix", str(tmp_path / "prefix"))
    assert paths.project_root() == share
    assert paths.work_root() == elsewhere
    assert paths.resolve_dir("results") == elsewhere / "results"


def test_the_installed_copy_carries_the_reference_digests(tmp_path, monkeypatch):
    share = tmp_path / "prefix" / "share" / "qrl-study"
    (share / "params").mkdir(parents=True)
    monkeypatch.setattr(paths, "_checkout", lambda: None)
    monkeypatch.setattr(sys, "prefix", str(tmp_path / "prefix"))
    assert digest.reference_digests("paper") is None
    (share / "reports" / "paper" / "digests").mkdir(parents=True)
    (share / "reports" / "paper" / "digests" / "index.json").write_text("{}")
    assert digest.reference_digests("paper") == share / "reports" / "paper" / "digests"
    shipped = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["data-files"]
    assert shipped["share/qrl-study/reports/paper/digests"] == ["reports/paper/digests/*"]


def test_relative_dirs_resolve_from_the_checkout_not_the_cwd(monkeypatch):
    monkeypatch.chdir(ROOT / "notebooks")  # where Jupyter starts a kernel
    assert paths.resolve_dir("results") == ROOT / "results"
    assert paths.resolve_dir("/abs/x") == Path("/abs/x")


# --------------------------------------------------------------------------- Makefile


def _make(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["make", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=60)


def test_make_help_lists_variables_and_the_default_profile():
    out = _make("help").stdout
    for var in ("PYTHON", "PROFILE", "NOTEBOOK", "DEVICE", "SCHEDULER", "REPORTS"):
        assert f"  {var}" in out
    assert "now: paper" in out and "lint" in out and "ls " in out


def test_make_passes_notebook_and_python_overrides():
    dry = _make("-n", "reproduce", "NOTEBOOK=supervised target_period", "PROFILE=smoke", "-o", ".venv/.done").stdout
    assert "--notebook supervised --notebook target_period" in dry and "--profile smoke" in dry
    elsewhere = _make("-n", "reproduce", "REPORTS=/tmp/mine", "-o", ".venv/.done").stdout
    assert "--reports /tmp/mine" in elsewhere
    clean = _make("-n", "clean").stdout
    assert "! -name paper" in clean, "make clean keeps the committed reference"
    missing = _make("setup", "PYTHON=no-such-python3.11", "VENV=/nonexistent/venv")
    assert missing.returncode != 0 and "no-such-python3.11 not found" in missing.stderr


# --------------------------------------------------------------------------- sweep axes


def test_overriding_a_swept_key_replaces_the_axis_and_its_labels():
    sweep = load_sweep(ROOT / "params" / "target_period.yaml", "smoke", {"dqn.target_every": 50})
    assert [(r.label, r.config.dqn.target_every) for r in sweep.runs] == [
        ("CartPole-v0 target_every=50", 50), ("Acrobot-v1 target_every=50", 50)]
    two = load_sweep(ROOT / "params" / "target_period.yaml", "smoke", {"dqn.target_every": [50, 100]})
    assert [r.tags["dqn.target_every"] for r in two.runs] == [50, 100, 50, 100]
    assert plots.describe(two.runs[1]) == "C = 100"


def test_overriding_a_key_an_axis_sets_is_an_error():
    with pytest.raises(SweepError, match="sweep axis 'qubits' varies model.n_qubits"):
        load_sweep(ROOT / "params" / "qubit_scaling.yaml", "smoke", {"model.n_qubits": 6})
    with pytest.raises(SweepError, match="varies dqn.target_every"):
        load_sweep(ROOT / "params" / "target_period.yaml", "smoke", {"dqn": {"target_every": 5}})


# --------------------------------------------------------------------------- study ls


def test_ls_lists_stored_and_missing_runs_with_labels(tmp_path, capsys):
    from study.records.store import Store

    sweep = load_sweep(ROOT / "params" / "target_period.yaml", "smoke")
    store = Store(tmp_path / "results")
    first = sweep.runs[0]
    store.put(first.kind, first.config, FAKE_DQN, {"wall_seconds": 1.5})
    assert main(["ls", str(ROOT / "params" / "target_period.yaml"), "--profile", "smoke",
                 "--results", str(tmp_path / "results")]) == 0
    out = capsys.readouterr().out
    key = store.key(first.kind, first.config)[:12]
    assert re.search(rf"stored +{key} +CartPole-v0 target_every=1 ", out)
    assert out.count("missing  ") == 7 and "1 of 8 stored, 7 missing" in out
    # A run merged from agent shards shows its shards' compute; a resumed one, that its wall time is a part.
    second, third = sweep.runs[1:3]
    store.put(second.kind, second.config, FAKE_DQN, {"shards": ["a", "b"],
                                                                          "shard_seconds": [60.0, 120.0]})
    store.put(third.kind, third.config, FAKE_DQN, {"wall_seconds": 30.0, "resumed": True})
    main(["ls", str(ROOT / "params" / "target_period.yaml"), "--profile", "smoke",
          "--results", str(tmp_path / "results")])
    out = capsys.readouterr().out
    assert "(2 shards, 3 min of compute" in out and "30 s after resuming" in out


# --------------------------------------------------------------------------- figures


def _fake_runs(tags_list, agents=3, env="CartPole-v0"):
    rng = np.random.default_rng(0)
    return [NS(config=NS(env=env, agents=agents), tags=t, metrics={"returns": rng.normal(size=(agents, 7))})
            for t in tags_list]


def test_labels_in_words_and_two_factors_by_style_and_colour():
    tags = [{"model.family": f, "model.input_scaling": i, "model.output_scaling": True}
            for f in ("skolik_baseline", "skolik_reuploading") for i in (True, False)]
    runs = _fake_runs(tags)
    assert plots.describe(runs[0]) == "Skolik baseline, input + output scaling"
    assert plots.describe(runs[3]) == "Skolik re-uploading, output scaling"
    st = plots.styles(runs)
    assert st[0]["linestyle"] == st[1]["linestyle"] != st[2]["linestyle"]
    assert st[0]["color"] == st[2]["color"] != st[1]["color"]


def test_ordered_axes_get_qualitative_colours_and_ticks_are_integers():
    import matplotlib.pyplot as plt

    runs = _fake_runs([{"qubits": q} for q in ("2", "4", "6", "8", "10", "12")])
    colours = [st["color"] for st in plots.styles(runs)]
    assert colours == list(plt.get_cmap("tab10").colors[:6]), "n = 2..12: neighbours easy to tell apart"
    many = plots.palette(12)
    assert len(set(many)) == 12 and many[-1] == plt.get_cmap("viridis")(0.8), "past ten: viridis without yellow"
    fig = plots.plot_returns(runs)
    ax = fig.axes[0]
    assert all(float(t).is_integer() for t in ax.get_xticks())
    fig.canvas.draw()
    legend = ax.get_legend().get_window_extent()
    assert legend.x0 > ax.get_window_extent().x1, "the legend sits outside the axes, to their right"
    plt.close(fig)
    one = _fake_runs([{"qubits": "2"}])
    one[0].metrics["returns"] = one[0].metrics["returns"][:, :1]  # a single episode (smoke Acrobot)
    fig = plots.plot_returns(one)
    fig.canvas.draw()
    lo, hi = fig.axes[0].get_xlim()
    assert [t for t in fig.axes[0].get_xticks() if lo <= t <= hi] == [1.0]
    plt.close(fig)


def test_every_figure_has_a_footer_with_profile_agents_and_shading(tmp_path):
    import matplotlib.pyplot as plt

    with plots.drawing(plots.FigureContext("smoke")):
        fig = plots.plot_returns(_fake_runs([{"model.entanglement": True}, {"model.entanglement": False}], agents=2))
    texts = " ".join(t.get_text() for t in fig.texts)
    assert "profile smoke" in texts and "2 agents" in texts and "shading" in texts
    paths = plots.save(fig, tmp_path, "fig")
    assert [p.suffix for p in paths] == [".png", ".pdf"] and all(p.stat().st_size > 1000 for p in paths)
    plt.close(fig)


# --------------------------------------------------------------------------- reports


def _report(out: Path, name: str, status: dict, claims: list | None = None) -> None:
    folder = out / "figures" / name
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "reproduce.json").write_text(json.dumps({"notebook": name, **status}))
    if claims is not None:
        (folder / "claims.json").write_text(json.dumps(claims))


def test_summary_merges_every_reported_notebook_and_lists_failures(tmp_path):
    out = tmp_path / "smoke"
    row = {"claim": "c" * 80, "numbers": "x = 1 | y = 2 " * 10, "verdict": "holds"}
    _report(out, "supervised", {"ok": True, "seconds": 3, "computed": 1, "cached": 1}, [row])
    _report(out, "target_period", {"ok": False, "stage": "notebook", "error": "cell 4: KeyError: 'loss'"})
    text = summary_markdown("smoke", out)
    assert "## supervised" in text and "## target_period" in text
    assert "- target_period (notebook): cell 4: KeyError: 'loss'" in text
    assert "x = 1 / y = 2 " * 10 in text, "the numbers column is never cut"
    assert "1 ran, 1 failed" in text


@pytest.mark.parametrize("other, code", [({"ok": False, "missing": True, "error": "no digest in d"}, 0),
                                         ({"ok": False, "stage": "notebook", "error": "cell 4: KeyError"}, 1)])
def test_reproduce_exit_status_counts_failures_not_notebooks_without_digests(tmp_path, monkeypatch, other, code):
    # A report folder keeps the status of notebooks not run this time (here: one left by `make report`).
    out = tmp_path / "reports" / "smoke"
    _report(out, "qubit_scaling", other)

    def fake_reproduce(profile, **kw):
        _report(out, "target_period", {"ok": True, "seconds": 1, "computed": 1, "cached": 0})
        return out / "summary.md"

    monkeypatch.setattr("study.reproduce.reproduce", fake_reproduce)  # the name the command imports when it runs
    argv = ["reproduce", "--profile", "smoke", "--notebook", "target_period", "--reports", str(tmp_path / "reports"),
            "--results", str(tmp_path / "results")]
    assert main(argv) == code


def test_no_process_prints_the_cartpole_v0_warning():
    """gymnasium's out-of-date notice for CartPole-v0 comes once per process, sweep workers included, where it
    split the progress bars: the package's environments never print it, whatever imported gymnasium first."""
    code = ("import warnings; warnings.simplefilter('default'); import gymnasium\n"
            "from study.numerics.envs import make_env; make_env('CartPole-v0').reset(seed=0)\n"
            "from multiprocessing import get_context\n"
            "with get_context('spawn').Pool(1) as pool: pool.map(make_env, ['CartPole-v0'])")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "out of date" not in done.stderr and done.stderr == ""


def test_summary_says_which_runs_a_partial_notebook_lacks(tmp_path):
    out = tmp_path / "paper"
    _report(out, "qubit_scaling", {"ok": True, "seconds": 3, "computed": 0, "cached": 8}, [])
    _report(out, "target_period", {"ok": True, "seconds": 3, "computed": 0, "cached": 8}, [])
    missing = ["CartPole-v0 qubits=10", "CartPole-v0 qubits=12"]
    (out / "figures" / "qubit_scaling" / "run_info.json").write_text(json.dumps({"runs": 10, "missing": missing}))
    text = summary_markdown("paper", out)
    partial = [line for line in text.splitlines() if line.startswith("**Partial**")]
    assert len(partial) == 1 and "2 of the sweep's runs" in partial[0] and "qubits=12" in partial[0]
    section = text.split("## qubit_scaling", 1)[1].split("\n## ", 1)[0]
    assert partial[0] in section
    variants = ["Acrobot-v1 pair=observables choice=alternative qubits=6", "Acrobot-v1 pair=observables "
                "choice=alternative qubits=8", "make_classification pair=data_seed_2 choice=alternative"]
    (out / "figures" / "qubit_scaling" / "run_info.json").write_text(json.dumps({"runs": 10, "missing": variants}))
    partial = [line for line in summary_markdown("paper", out).splitlines() if line.startswith("**Partial**")]
    assert "3 of the sweep's runs are not in it yet (observables: 2 runs; data_seed_2: 1 run)" in partial[0]


def _tiny_notebook(path: Path, source: str) -> None:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "language": "python", "display_name": "Python 3"}
    params = nbformat.v4.new_code_cell("profile = 'smoke'\nresults_dir = 'results'\nfigures_dir = 'figures'")
    params.metadata["tags"] = ["parameters"]
    nb.cells = [nbformat.v4.new_markdown_cell("# tiny"), params, nbformat.v4.new_code_cell(source)]
    nbformat.write(nb, path)


@pytest.mark.slow
def test_reproduce_goes_on_past_a_failing_notebook(tmp_path):
    root = tmp_path / "proj"
    (root / "notebooks").mkdir(parents=True)
    (root / "params").mkdir()
    _tiny_notebook(root / "notebooks" / "bad.ipynb", "raise ValueError('no such metric: loss')")
    _tiny_notebook(root / "notebooks" / "good.ipynb", "print(profile)")
    summary = reproduce("smoke", reports=tmp_path / "reports", results=tmp_path / "results",
                        notebooks=["bad", "good"], root=root, progress=False)
    text = summary.read_text()
    assert "- bad (notebook): cell 3: ValueError: no such metric: loss" in text
    out = summary.parent
    assert (out / "good.ipynb").exists() and (out / "good.html").exists() and (out / "bad.failed.ipynb").exists()
    injected = [c for c in nbformat.read(out / "good.ipynb", as_version=4).cells
                if "injected-parameters" in c.metadata.get("tags", [])][0].source
    assert str(tmp_path) in injected  # outside the checkout: absolute; inside it: relative (test_notebooks)
    again = reproduce("smoke", reports=tmp_path / "reports", results=tmp_path / "results",
                      notebooks=["good"], root=root, progress=False).read_text()
    assert "## bad" in again and "## good" in again, "a partial reproduce keeps the other notebooks"


@pytest.mark.parametrize("stop, kept", [(KeyboardInterrupt, True), (RuntimeError("worker died"), False)])
def test_a_sweep_stopped_with_ctrl_c_leaves_the_previous_report(tmp_path, monkeypatch, stop, kept):
    from study import reproduce as R

    out = tmp_path / "reports" / "paper"
    out.mkdir(parents=True)
    for old in ("target_period.ipynb", "target_period.html"):
        (out / old).write_text("the committed reference")

    def stopped(*args, **kwargs):
        raise stop

    monkeypatch.setattr(R, "run_sweep_first", stopped)
    if kept:
        with pytest.raises(KeyboardInterrupt):
            R.reproduce_one(tmp_path, "target_period", "paper", out, tmp_path / "results", progress=False)
    else:  # a failed sweep: its status says so, and no notebook of an earlier run stands beside it
        assert not R.reproduce_one(tmp_path, "target_period", "paper", out, tmp_path / "results")["ok"]
    assert (out / "target_period.ipynb").exists() == kept and (out / "target_period.html").exists() == kept


# --------------------------------------------------------------------------- notebooks' helpers


def test_paper_profile_warns_with_the_estimate_before_computing(tmp_path, capsys, monkeypatch):
    from study.records.store import Store

    sweep = notebook.load("target_period", "paper")
    monkeypatch.setattr(notebook, "forecast", lambda specs, store, workers: (7200.0, 8))
    notebook._warn_before_compute(sweep, list(sweep.runs), Store(tmp_path), workers=2)
    out = capsys.readouterr().out
    assert out.startswith("WARNING: profile 'paper'") and "8 of 8 runs" in out and "about 2 h 0 min on 2" in out


def test_warning_before_compute_uses_the_scheduling_forecast(tmp_path, capsys):
    from study.records.store import Store

    sweep = notebook.load("target_period", "smoke")
    notebook._warn_before_compute(sweep, list(sweep.runs), Store(tmp_path), workers=1)
    out = capsys.readouterr().out
    assert "8 of 8 runs are not stored" in out and " on 1 local worker)" in out, out


def test_stored_only_never_trains_and_says_what_is_missing(tmp_path, capsys):
    sweep = notebook.load("target_period", "smoke")
    with pytest.raises(LookupError, match="none of the 8 runs of target_period"):
        notebook.compute_or_load(sweep, tmp_path / "results", stored_only=True)
    from study.records.store import Store

    first = sweep.runs[0]
    Store(tmp_path / "results").put(first.kind, first.config, FAKE_DQN, {})
    results, info = notebook.compute_or_load(sweep, tmp_path / "results", stored_only=True)
    assert len(results) == 1 and info["computed"] == 0 and len(info["missing"]) == 7
    assert "missing (7): CartPole-v0 target_every=500" in capsys.readouterr().out
