"""The researcher's loop: change one knob (SET, --set, a notebook's overrides), see it named in every hint,
footer and run_info.json, and draw it against the reference with both verdicts (smoke data, no Jupyter)."""
from __future__ import annotations

import dataclasses
import json
import shlex
import subprocess
from pathlib import Path

import matplotlib
import pytest

from study import compare, notebook
from study.base.config import ConfigError
from study.cli import EXIT_OK, EXIT_USAGE, main
from study.figures import plots
from study.pages import page_problems
from study.pipeline.overrides import parse_assignments
from study.pipeline.specs import command
from study.pipeline.sweep import load_sweep
from study.pipeline.sweep_file import SweepError

matplotlib.use("Agg")
ROOT = Path(__file__).resolve().parents[2]
TARGET = ROOT / "params" / "target_period.yaml"
FAST = "agents=1 dqn.episodes=1"  # the target-period smoke sweep, cut to seconds
CARTPOLE = ["--only", "group=CartPole-v0"]  # its short-episode half
KNOB = "lr.variational=0.01"


# --------------------------------------------------------------------------- overrides as text


def test_one_set_text_holds_several_assignments_and_lists_stay_whole():
    assert parse_assignments("lr.variational=0.01 dqn.target_every=[50, 100]  agents=5") == {
        "lr.variational": 0.01, "dqn.target_every": [50, 100], "agents": 5}
    assert parse_assignments(["a=1", "b=x y"]) == {"a": 1, "b": "x y"}
    with pytest.raises(SweepError, match=r"^--set 'agents': expected KEY=VALUE"):
        parse_assignments("agents")


@pytest.mark.parametrize("bad, match", [
    (5, r"^overrides = 5: expected a dict of dotted config keys or key=value text"),
    (["lr=1"], r"^overrides = \['lr=1'\]: expected a dict"),
    ({1: 2}, r"^overrides: key 1 is not a \(dotted\) config key name"),
    ("lr.variational", r"^overrides 'lr.variational': expected KEY=VALUE"),
])
def test_a_notebook_overrides_of_the_wrong_type_is_one_line(bad, match):
    with pytest.raises(ConfigError, match=match) as e:
        notebook.load("target_period", "smoke", bad)
    assert "\n" not in str(e.value)


def test_overrides_as_text_work_in_a_notebook_as_with_papermill_p():
    """`papermill ... -p overrides "lr.variational=0.01"` passes a string: it means what SET means."""
    assert notebook.load("target_period", "smoke", "lr.variational=0.01").overrides == {"lr.variational": 0.01}


def test_knob_names_in_overrides_set_their_config_keys():
    assert notebook.config_overrides({"episodes": 50, "agents": 3, "lr.variational": 0.01}) == {
        "dqn.episodes": 50, "agents": 3, "lr.variational": 0.01}
    assert notebook.config_overrides("episodes=7") == {"dqn.episodes": 7}
    with pytest.raises(ConfigError, match=r"^overrides: 'episodes' and 'dqn.episodes' name the same config key"):
        notebook.config_overrides({"dqn.episodes": 5, "episodes": 6})


@pytest.mark.parametrize("options, match", [
    ({"agents": 3}, r"^options: unknown key 'agents'; known: device, scheduler, workers, results_dir, figures_dir, "
                    r"reference, stored_only \(what the runs compute.*goes in overrides\)$"),
    ({"workers": "two"}, r"^options.workers: expected an integer, got 'two'$"),
    ({"stored_only": "yes"}, r"^options.stored_only: expected true or false, got 'yes'$"),
    ("device=cuda", r"^options = 'device=cuda': expected a dict with some of device, scheduler"),
])
def test_a_wrong_option_is_one_line_before_anything_runs(options, match, tmp_path, monkeypatch):
    monkeypatch.setattr(notebook, "compute_or_load",
                        lambda *a, **k: pytest.fail("computed before the options were checked"))
    with pytest.raises(ConfigError, match=match) as e:
        notebook.setup("target_period", "smoke", {}, options)
    assert "\n" not in str(e.value)


def test_an_unknown_override_is_still_one_line():
    with pytest.raises(ConfigError) as e:
        notebook.setup("target_period", "smoke", {"bogus.key": 1}, {"stored_only": True})
    assert "bogus" in str(e.value) and "\n" not in str(e.value)


def test_options_keep_their_documented_defaults():
    opts = notebook.RunOptions.of(None)
    assert (opts.device, opts.workers, opts.results_dir, opts.figures_dir, opts.stored_only) == (
        "cpu", None, "results", "figures", False)
    assert notebook.RunOptions.of({"device": "auto", "workers": 0}).workers == 0
    docs = {f.name: f.metadata.get("doc", "") for f in dataclasses.fields(notebook.RunOptions)}
    assert all(docs.values()), docs


def test_the_command_a_hint_prints_computes_the_same_runs():
    sweep = load_sweep(TARGET, "smoke", {"lr.variational": 0.01, "dqn.target_every": [50, 100], "device": "cpu"})
    line = command(sweep)
    assert line.startswith("python -m study run params/target_period.yaml --profile smoke --set ")
    assert "device" not in line, "the default device says nothing"
    args = shlex.split(line)[4:]
    again = load_sweep(ROOT / args[0], args[2], parse_assignments(args[4::2]))
    assert [r.config for r in again.runs] == [r.config for r in sweep.runs]


def test_hints_carry_the_overrides(tmp_path, capsys):
    sweep = notebook.load("target_period", "smoke", {"lr.variational": 0.01})
    with pytest.raises(LookupError, match=r"--set lr\.variational=0\.01"):
        notebook.compute_or_load(sweep, tmp_path, stored_only=True)
    assert main(["ls", str(TARGET), "--profile", "smoke", "--set", KNOB, "--results", str(tmp_path)]) == EXIT_OK
    out = capsys.readouterr().out
    assert "compute: python -m study run params/target_period.yaml --profile smoke --set lr.variational=0.01" in out


# --------------------------------------------------------------------------- make


def _make(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["make", "-C", str(ROOT), "-n", "-o", ".venv/.done", *args], capture_output=True,
                          text=True, timeout=60)


@pytest.mark.parametrize("target", ["run", "plan", "ls", "reproduce", "compare"])
def test_make_passes_set_to_every_target_of_the_loop(target):
    dry = _make(target, "NOTEBOOK=target_period", "PROFILE=quick", f"SET={KNOB} agents=5")
    assert dry.returncode == 0, dry.stderr
    assert f"--set '{KNOB} agents=5'" in dry.stdout and "--profile quick" in dry.stdout
    assert "target_period" in dry.stdout


@pytest.mark.parametrize("target", ["run", "plan", "compare"])
def test_make_says_the_overrides_it_applies_and_passes_workers(target):
    dry = _make(target, "NOTEBOOK=target_period", "PROFILE=quick", f"SET={KNOB}", "WORKERS=2")
    assert dry.returncode == 0, dry.stderr
    assert f"make {target}: PROFILE=quick, overrides: {KNOB}; WORKERS=2" in dry.stdout
    assert "--workers 2" in dry.stdout
    plain = _make(target, "NOTEBOOK=target_period").stdout
    assert f"make {target}: PROFILE=paper, overrides: none'" in plain and "--workers" not in plain


def test_make_runs_from_another_folder_with_f(tmp_path):
    dry = subprocess.run(["make", "-f", str(ROOT / "Makefile"), "-n", "plan", "NOTEBOOK=supervised", "PROFILE=quick"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert dry.returncode == 0, dry.stderr
    assert "No rule" not in dry.stderr and "for f in params/supervised.yaml" in dry.stdout
    assert "study plan $f --profile quick" in dry.stdout


def test_make_lab_passes_allow_root_only_as_root():
    import os

    dry = _make("lab").stdout
    assert "jupyter lab notebooks/" in dry
    assert ("--allow-root" in dry) == (os.geteuid() == 0)


def test_make_plan_honours_notebook():
    dry = _make("plan", "NOTEBOOK=supervised").stdout
    assert "params/supervised.yaml" in dry and "params/target_period.yaml" not in dry


@pytest.mark.parametrize("target", ["run", "ls", "plan", "compare"])
def test_a_misspelt_notebook_is_one_line_naming_the_choices(target):
    dry = _make(target, "NOTEBOOK=target_perod")
    assert dry.returncode != 0
    assert "NOTEBOOK=target_perod: no such notebook; choose from" in dry.stderr and "target_period" in dry.stderr
    assert len(dry.stderr.strip().splitlines()) == 1


def test_study_run_refuses_a_second_store_inside_notebooks(store, monkeypatch, capsys):
    monkeypatch.chdir(ROOT / "notebooks")
    assert main(["run", "target_period", "--profile", "smoke"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "notebooks/" in err and "--results DIR" in err
    assert not (ROOT / "notebooks" / "results").exists()
    assert main(["run", "target_period", "--profile", "smoke", *CARTPOLE, "--results", str(store),
                 "--workers", "0", "--no-progress"]) == EXIT_OK, "a store named there is used"
    assert f"results store: {store}" in capsys.readouterr().out


# --------------------------------------------------------------------------- smoke runs and the reference


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """The CartPole target-period smoke runs as the profile has them and, cut short, with the knob: computed
    once in this process."""
    root = tmp_path_factory.mktemp("results")
    for extra in ([], ["--set", f"{FAST} {KNOB}"]):
        assert main(["run", str(TARGET), "--profile", "smoke", *extra, *CARTPOLE, "--results", str(root),
                     "--workers", "0", "--no-progress"]) == EXIT_OK
    return root


def test_footers_and_run_info_name_the_overrides(store, tmp_path):
    nb = notebook.setup("target_period", "smoke", f"{FAST} {KNOB}",
                        {"reference": False, "results_dir": store, "figures_dir": tmp_path, "stored_only": True})
    with plots.drawing(nb.context):
        fig = plots.plot_returns(nb.results)
    footer = " ".join(t.get_text() for t in fig.texts)
    assert "profile smoke" in footer and "overrides" in footer and KNOB in footer
    nb.claims()
    info = json.loads((tmp_path / "target_period" / "run_info.json").read_text())
    assert info["overrides"] == {"agents": 1, "dqn.episodes": 1, "lr.variational": 0.01}


def test_a_notebook_judges_against_the_committed_reference_by_default(store, tmp_path, capsys):
    # the short knob names in overrides: agents, and episodes for dqn.episodes
    nb = notebook.setup("target_period", "smoke", {"agents": 1, "episodes": 1, "lr.variational": 0.01},
                        {"results_dir": store, "figures_dir": tmp_path, "stored_only": True})
    assert nb.reference is not None and nb.reference.profile == "paper"
    assert "reference: reports/paper/digests (profile paper)" in capsys.readouterr().out
    table = nb.claims()
    frame = table.frame
    assert list(frame.columns) == ["claim", "numbers", "verdict", "reference numbers", "reference verdict"]
    committed = json.loads((ROOT / "reports/paper/figures/target_period/claims.json").read_text())
    assert sorted(frame["reference verdict"]) == sorted(r["verdict_label"] for r in committed)
    only_theirs = frame[frame["verdict"] == "-"]
    assert len(only_theirs) and all("Acrobot" in c for c in only_theirs["claim"]), "rows only the reference has"
    assert all("CartPole" in c for c in frame[frame["verdict"] != "-"]["claim"])
    assert "Reference: reports/paper/digests (profile paper)" in str(table)
    assert json.loads((tmp_path / "target_period" / "run_info.json").read_text())["reference"].startswith("reports/")
    plain = notebook.setup("target_period", "paper", options={"results_dir": "reports/paper/digests",
                                                                "figures_dir": tmp_path})
    assert plain.reference is None, "the reference's own configuration needs no reference"


def test_a_reference_that_is_not_a_folder_is_one_line(store, tmp_path):
    with pytest.raises(ConfigError, match=r"^reference 'nowhere': no such folder"):
        notebook.setup("target_period", "smoke", options={"reference": "nowhere", "results_dir": store,
                                                           "figures_dir": tmp_path})


def test_claims_with_a_reference_store_show_both_verdicts(store, capsys):
    """A results store as reference: the same profile without the overrides, judged from its runs."""
    assert main(["claims", str(TARGET), "--profile", "smoke", "--set", f"{FAST} {KNOB}", *CARTPOLE,
                 "--results", str(store), "--reference", str(store), "--json"]) == EXIT_OK
    out = json.loads(capsys.readouterr().out)
    assert out["claims"] and out["reference_claims"] and "(profile smoke)" in out["reference"]
    assert len(out["reference_claims"]) == len(out["claims"]), "the same claim 6 rows on CartPole"
    assert all("CartPole" in r["claim"] for r in out["reference_claims"])


def test_overlay_draws_each_reference_curve_dashed_in_its_runs_colour_and_labelled(store):
    from study.studies import target_period as st

    mine = load_sweep(TARGET, "smoke", parse_assignments(f"{FAST} {KNOB}"))
    ref = compare.load_reference(mine, ROOT / "reports" / "paper" / "digests")
    yours, _ = notebook.compute_or_load(mine, store, stored_only=True)
    fig, ref_fig = st.PANELS["fig5_target_returns_loss"](yours), st.PANELS["fig5_target_returns_loss"](ref.results)
    own = {id(ax): {ln.get_label(): ln for ln in ax.get_lines()} for ax in fig.axes}
    cartpole = [ax for ax in ref_fig.axes if ax.get_title() == "CartPole-v0"]
    ref_labels = [ln.get_label() for ln in cartpole[0].get_lines()]
    assert ref_labels == ["C = 1", "C = 500", "C = 1000", "C = 2500"], "the reference's CartPole panel"
    assert compare.overlay(fig, ref_fig) == 4 * len(fig.axes), "C = 1..2500 under each panel (returns and loss)"
    for ax in fig.axes:
        drawn = [ln for ln in ax.get_lines() if ln.get_label().endswith(compare.REFERENCE_SUFFIX)]
        assert [ln.get_label() for ln in drawn] == [f"{lab}{compare.REFERENCE_SUFFIX}" for lab in ref_labels], \
            "every reference line is labelled with its run"
        for line in drawn:
            assert line.get_linestyle() == "--", "dashed"
            run = own[id(ax)].get(line.get_label().removesuffix(compare.REFERENCE_SUFFIX))
            assert run is not None and line.get_color() == run.get_color(), "in the colour of the run it matches"
    legend = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    assert legend[:2] == ["C = 1", f"C = 1{compare.REFERENCE_SUFFIX}"] and len(legend) == 8, legend
    assert fig.axes[0].get_xlim()[1] >= 300, "the returns axes grew to the reference's 300 episodes"


def test_a_reference_curve_no_run_matches_is_grey_and_labelled(store):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([1, 2], [1, 2], label="C = 50")
    ax.legend()
    ref_fig, ref_ax = plt.subplots()
    ref_ax.plot([1, 2, 3], [0, 1, 2], label="C = 500")
    assert compare.overlay(fig, ref_fig) == 1
    line = ax.get_lines()[-1]
    assert line.get_label() == "C = 500 (reference)" and line.get_color() in compare.UNMATCHED
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["C = 50", "C = 500 (reference)"]


def test_study_compare_draws_the_run_against_the_reference(store, tmp_path, capsys):
    out = tmp_path / "compare"
    assert main(["compare", str(TARGET), "--profile", "smoke", "--set", f"{FAST} {KNOB}", *CARTPOLE,
                 "--results", str(store),
                 "--out", str(out), "--workers", "0", "--no-progress"]) == EXIT_OK
    printed = capsys.readouterr().out
    assert "reference verdict" in printed and "[compare] wrote" in printed
    folder = out / "target_period-smoke-agents=1_dqn.episodes=1_lr.variational=0.01"
    from study.studies import target_period as st

    assert {p.stem for p in folder.glob("*.png")} == set(st.PANELS) == {p.stem for p in folder.glob("*.pdf")}
    page = (folder / "compare.md").read_text()
    assert "profile smoke" in page and "lr.variational=0.01" in page and "reports/paper/digests (profile paper)" in page
    assert "| claim | numbers | verdict | reference numbers | reference verdict |" in page
    assert "Too short to judge: 1 episode per agent" in page, "a one-episode run says nothing can be judged"
    record = json.loads((folder / "compare.json").read_text())
    committed = json.loads((ROOT / "reports/paper/figures/target_period/claims.json").read_text())
    assert record["overrides"]["lr.variational"] == 0.01 and record["reference_claims"] == committed
    assert load_sweep(TARGET, "smoke", {"device": "cpu"}).shown_overrides == {}
    assert page_problems(folder) == [] and page_problems(out) == []


def test_two_compares_with_different_overrides_both_remain_listed_in_the_index(store, tmp_path):
    out = tmp_path / "compare"
    for extra in (["--set", f"{FAST} {KNOB}"], []):
        assert main(["compare", str(TARGET), "--profile", "smoke", *extra, *CARTPOLE, "--results", str(store),
                     "--out", str(out), "--workers", "0", "--no-progress"]) == EXIT_OK
    folders = sorted(p.parent.name for p in out.glob("*/compare.md"))
    assert folders == ["target_period-smoke", "target_period-smoke-agents=1_dqn.episodes=1_lr.variational=0.01"]
    index = (out / "index.html").read_text()
    assert all(f'href="{f}/compare.html"' in index for f in folders)


def test_a_comparison_folder_is_named_from_notebook_profile_and_overrides():
    sweep = load_sweep(TARGET, "smoke", parse_assignments("dqn.target_every=[50, 100] agents=5"))
    assert compare.folder_name(sweep) == "target_period-smoke-dqn.target_every=_50_100_agents=5"
    long = load_sweep(TARGET, "smoke", {"lr.variational": 0.01, "dqn.batch_size": 16, "dqn.gamma": 0.98,
                                        "dqn.epsilon_decay": 0.95, "dqn.buffer_size": 5000, "agents": 7})
    name = compare.folder_name(long)
    assert len(name) < 120 and name.startswith("target_period-smoke-")
    assert compare.folder_name(load_sweep(TARGET, "quick")) == "target_period-quick"


def test_a_one_episode_panel_says_it_is_too_short():
    import matplotlib.pyplot as plt
    import numpy as np

    class R:  # one run of one agent, one episode
        config = load_sweep(TARGET, "smoke", parse_assignments(FAST)).runs[0].config
        tags = {"dqn.target_every": 1}
        metrics = {"returns": np.ones((1, 1))}

    fig = plots.plot_returns([R()])
    assert any("too short to show anything: 1 episode per line" in t.get_text() for t in fig.axes[0].texts)
    plt.close(fig)


# --------------------------------------------------------------------------- reproduce: Ctrl-C, overrides, tally


def _previous_report(out: Path, name: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for ext in (".ipynb", ".html"):
        (out / f"{name}{ext}").write_text(f"the previous {ext}")


def test_ctrl_c_in_the_notebook_stage_keeps_the_previous_report(tmp_path, monkeypatch):
    from study import reproduce as rp

    out = tmp_path / "smoke"
    _previous_report(out, "barren_plateau")
    monkeypatch.setattr(rp, "run_sweep_first", lambda *a: {"runs": 1, "computed": 0, "cached": 1})

    def stopped(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(rp, "execute_notebook", stopped)
    with pytest.raises(KeyboardInterrupt):
        rp.reproduce_one(ROOT, "barren_plateau", "smoke", out, tmp_path / "results")
    assert [(out / f"barren_plateau{e}").read_text() for e in (".ipynb", ".html")] == [
        "the previous .ipynb", "the previous .html"]


@pytest.mark.slow
def test_ctrl_c_during_a_notebook_is_one_line_and_keeps_the_report(tmp_path):
    """A real Ctrl-C (SIGINT to the process group, as a terminal sends it) while papermill runs the kernel."""
    import os
    import signal
    import sys
    import time

    out = tmp_path / "reports" / "smoke"
    _previous_report(out, "barren_plateau")
    log = tmp_path / "log"
    with log.open("w") as f:
        p = subprocess.Popen([sys.executable, "-m", "study", "reproduce", "--profile", "smoke", "--notebook",
                              "barren_plateau", "--reports", str(tmp_path / "reports"), "--results",
                              str(tmp_path / "results"), "--no-progress"], cwd=ROOT, stdout=f, stderr=subprocess.STDOUT,
                             start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        deadline = time.monotonic() + 300
        while "executing the notebook" not in log.read_text() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(3)  # the kernel is up and running cells
        os.killpg(p.pid, signal.SIGINT)
        assert p.wait(timeout=120) == 130
    text = log.read_text()
    assert "Traceback" not in text and "zmq" not in text.lower(), text
    assert text.strip().splitlines()[-1] == "python -m study reproduce: interrupted (completed runs are stored)"
    assert (out / "barren_plateau.html").read_text() == "the previous .html"
    assert not list(out.glob(".*partial*"))


def test_reproduce_passes_the_overrides_to_the_sweep_and_the_notebook(tmp_path, monkeypatch):
    from study import reproduce as rp

    seen = {}
    monkeypatch.setattr(rp, "run_sweep_first", lambda *a: seen.setdefault("sweep", a[-1]) and {"runs": 0})
    monkeypatch.setattr(rp, "execute_notebook", lambda root, name, out, params, cwd=None: seen.setdefault("nb", params))
    assert rp.reproduce_one(ROOT, "target_period", "smoke", tmp_path, tmp_path / "r", overrides={"agents": 1})["ok"]
    assert seen["sweep"] == {"agents": 1} and seen["nb"]["overrides"] == {"agents": 1}


def test_the_terminal_prints_the_verdict_tally(tmp_path):
    from study.reproduce import STATUS, tally

    claims = {"target_period": ["holds", "holds", "does not hold"], "supervised": ["not enough data"]}
    for name, verdicts in claims.items():
        folder = tmp_path / "figures" / name
        folder.mkdir(parents=True)
        (folder / "claims.json").write_text(json.dumps([{"verdict": v} for v in verdicts]))
        (folder / STATUS).write_text(json.dumps({"notebook": name, "ok": True}))
    assert tally(tmp_path) == ("verdicts: 2 of 4 verdicts on the paper's sentences hold, 1 do not hold, 1 have not "
                               "enough data (over 2 notebooks)")


def test_a_finished_task_leaves_one_line_and_no_bar_for_the_closing_line_to_land_on(capsys):
    from study.pipeline.progress import Bars

    bars = Bars(True, {0: "CartPole-v0 C=1", 1: "CartPole-v0 C=500"}, 2, "target_period")
    for rid in (0, 1):
        bars.handle(("progress", rid, 3, 10, {"mean_return": 20.5}))
    assert all(not b.leave for b in bars.bars.values()), "a running task's bar is cleared when it ends"
    bars.finished(0, True)
    bars.finished(1, False)
    bars.close()
    err = capsys.readouterr()
    lines = (err.out + err.err).replace("\r", "\n").splitlines()
    assert any(line.startswith("CartPole-v0 C=1: done in") and "mean_return=20.5" in line for line in lines)
    assert any(line.startswith("CartPole-v0 C=500: FAILED in") for line in lines)
