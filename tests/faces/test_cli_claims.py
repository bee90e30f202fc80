"""`python -m study claims`: verdict tables from stored smoke results, without Jupyter or training."""
from __future__ import annotations

import json

import pytest

from study.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE, main
from study.judging.verdict import OUTCOMES

SMOKE = ("barren_plateau", "supervised", "target_period")
SMALLER = {"target_period": ["--set", "agents=1", "--set", "dqn.episodes=1"]}  # the RL smoke, cut to seconds


def args(name, store):
    return [f"params/{name}.yaml", "--profile", "smoke", "--results", str(store), *SMALLER.get(name, [])]


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """Smoke results of a few studies, computed once in this process."""
    root = tmp_path_factory.mktemp("results")
    for name in SMOKE:
        assert main(["run", *args(name, root), "--workers", "0", "--no-progress"]) == EXIT_OK
    return root


def test_missing_runs_exit_non_zero_with_one_line(tmp_path, capsys):
    """Nothing is trained: a missing run is one line naming the command that computes it."""
    status = main(["claims", "params/target_period.yaml", "--profile", "smoke", "--results", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert status == EXIT_FAILED and len(err.splitlines()) == 1
    assert "8 of 8 runs not in" in err and "LookupError" not in err and "--debug" not in err, err
    assert "python -m study run params/target_period.yaml --profile smoke" in err


@pytest.mark.parametrize("name", SMOKE)
def test_table_from_stored_smoke_results(store, name, capsys):
    assert main(["claims", *args(name, store)]) == EXIT_OK
    out = capsys.readouterr().out
    assert "not the paper's settings" in out and f"{name}, profile smoke" in out
    assert any(o in out for o in OUTCOMES)


@pytest.mark.parametrize("name", SMOKE)
def test_json_records(store, name, capsys):
    assert main(["claims", *args(name, store), "--json"]) == EXIT_OK
    records = json.loads(capsys.readouterr().out)
    assert records and all(r["verdict"] in OUTCOMES and "robustness" in r and "details" in r for r in records)
    assert all(r["paper_settings"] is False for r in records)
    judged = [r for r in records if r["robustness"] is not None]
    assert all(0 <= r["robustness"] <= 1 and r["verdict_label"].endswith("%)") for r in judged)


def test_claim10_rows_for_both_data_settings(store, capsys):
    main(["claims", *args("supervised", store), "--json"])
    envs = {r["env"].split(" ")[0] for r in json.loads(capsys.readouterr().out)}
    assert envs == {"informative=two", "informative=all"}


def test_a_sweep_no_study_reads_is_a_usage_error(tmp_path, capsys):
    other = tmp_path / "other.yaml"
    other.write_text("kind: barren_plateau\ndescription: x\ngroups:\n  g: {set: {cost: local}}\n"
                     "profiles:\n  paper: {}\n")
    assert main(["claims", str(other), "--results", str(tmp_path)]) == EXIT_USAGE
    assert "no study reads this sweep file" in capsys.readouterr().err


def test_one_missing_run_is_named(store, tmp_path, capsys):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(store, copy)
    shutil.rmtree(next(p for p in (copy / "supervised").iterdir() if (p / "config.json").exists()))
    status = main(["claims", *args("supervised", copy)])
    err = capsys.readouterr().err.strip()
    assert status == EXIT_FAILED and len(err.splitlines()) == 1 and "1 of 4 runs not in" in err


def test_relative_results_and_bare_sweep_names_work_from_any_directory(store, monkeypatch, capsys):
    """--results is taken from the current directory, as by `run`; a bare sweep name finds the project's params/."""
    monkeypatch.chdir(store.parent)
    assert main(["claims", "barren_plateau", "--profile", "smoke", "--results", store.name]) == EXIT_OK
    assert "barren_plateau, profile smoke" in capsys.readouterr().out
    assert main(["ls", "barren_plateau", "--profile", "smoke", "--results", store.name]) == EXIT_OK
    out = capsys.readouterr().out
    assert f"results store: {store}\n" in out and "2 of 2 stored" in out, out
