"""Digests (study.records.digest) give the same curves and verdicts as the full metrics; whoever stores a run writes
them; a sweep is served from an exported digest folder; `report` redraws a notebook from digests without training."""
from __future__ import annotations

import io
import json
import shutil
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from study.numerics.models import ModelConfig
from study.records import digest
from study.records import metrics as M
from study.records.store import Store
from study.trainers.dqn import DQNConfig, DQNRunConfig, execute

RANDOM = {"CartPole-v0": 22.0}  # random-policy return, fixed so that the test plays no extra episodes


@dataclass
class Run:
    config: Any
    metrics: dict
    tags: dict
    key: str  # the store key: a run's bootstrap resamples are drawn by it


def tiny_config(target_every: int, seed: int = 1) -> DQNRunConfig:
    model = ModelConfig(family="skolik_reuploading", n_qubits=4, n_layers=2, input_scaling=True,
                        output_scaling=True, observables=("Z0Z1", "Z2Z3"))
    return DQNRunConfig(env="CartPole-v0", agents=3, seed=seed, dqn=DQNConfig(episodes=25, target_every=target_every),
                        model=model)


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """Three tiny real DQN runs (C = 1, 20, 100; about 500 training steps per agent) in a fresh store."""
    store = Store(tmp_path_factory.mktemp("store"))
    return [digest.store_run(store, "dqn", cfg, execute(cfg)) for cfg in (tiny_config(c) for c in (1, 20, 100))]


def test_a_stored_run_has_a_digest_next_to_its_metrics(stored):
    for r in stored:
        assert (r.path / digest.DIGEST_FILE).exists() and (r.path / "metrics.npz").exists()
        d = digest.of_result(r)
        assert int(d["step_stride"]) == digest.STEP_STRIDE and int(d["digest_version"]) == digest.DIGEST_VERSION
        kept = set(r.metrics) - set(digest.UNREAD)  # the keys figures and claims read, plus block statistics
        assert kept <= set(d) and not set(digest.UNREAD) & set(d) and "loss.agent_var" not in d
        for key in ("returns", "lengths", "epsilon", "solved_episode"):
            np.testing.assert_array_equal(d[key], r.metrics[key])  # episode data in full
        assert d["grad_norm_total"].dtype == np.float32
        assert d["grad_norm_total"].shape[1] == -(-r.metrics["grad_norm_total"].shape[1] // digest.STEP_STRIDE)


def test_digest_curves_equal_full_data_curves(stored):
    for r in stored:
        full, small = r.metrics, digest.of_result(r)
        assert M.steps_before_first_stop(full) == M.steps_before_first_stop(small) >= 300
        np.testing.assert_array_equal(M.training_steps(full), M.training_steps(small))
        for cut in (True, False):
            for a, b in zip(M.gradient_stats(full, before_solve=cut), M.gradient_stats(small, before_solve=cut),
                            strict=True):
                assert len(a) == len(b) > 0
                np.testing.assert_allclose(b, a, rtol=1e-5)
        np.testing.assert_allclose(M.loss_curve(small), M.loss_curve(full), rtol=1e-5)
        (x, s), (y, t) = M.agent_series(full, "loss"), M.agent_series(small, "loss")
        assert s == t == M.RESOLUTION == digest.STEP_STRIDE
        np.testing.assert_allclose(y, x, rtol=1e-5)


def test_digest_rolling_mean_is_exact_at_every_block_end():
    rng = np.random.default_rng(0)
    norms = rng.lognormal(size=(4, 1234))
    norms[0, 1000:] = np.nan  # the first agent stops after 1000 steps
    full = {"grad_norm_total": norms, "train_env_step": np.where(np.isnan(norms), np.nan, 1.0)}
    mean, var = M.gradient_stats(full)
    cut = norms[:, :1000]
    exact_mean, exact_var = M.rolling_mean(cut.mean(0), 100), M.rolling_mean(cut.var(0), 100)
    ends = np.arange(M.RESOLUTION - 1, 1000, M.RESOLUTION)
    np.testing.assert_allclose(mean[ends], exact_mean[ends])
    np.testing.assert_allclose(var[ends], exact_var[ends])
    small = digest.make(full)
    np.testing.assert_allclose(M.gradient_stats(small)[1], var, rtol=1e-5)


def verdict_rows(verdicts) -> list[tuple]:
    return [(v.claim, v.part, v.env, v.outcome) for v in verdicts]


def test_digest_verdicts_equal_full_verdicts(stored):
    from study.studies import qubit_scaling, target_period

    full = [Run(r.config, r.metrics, {"dqn.target_every": r.config.dqn.target_every}, r.key) for r in stored]
    small = [Run(r.config, digest.of_result(r), {"dqn.target_every": r.config.dqn.target_every}, r.key)
             for r in stored]
    for study, kwargs in ((target_period, {"random_returns": RANDOM}), (qubit_scaling, {})):
        a, b = study.claims(full, **kwargs), study.claims(small, **kwargs)
        assert verdict_rows(a) == verdict_rows(b)
        for va, vb in zip(a, b, strict=True):
            assert (va.robustness is None) == (vb.robustness is None)
            if va.robustness is not None:
                assert abs(va.robustness - vb.robustness) < 0.02, va.claim


def test_digest_size_and_version(stored, tmp_path):
    r = stored[0]
    path = digest.write(tmp_path, r.metrics)
    full = io.BytesIO()
    np.savez(full, **r.metrics)
    assert path.stat().st_size < full.getbuffer().nbytes / 5
    d = digest.load(path)
    bad = dict(d, digest_version=np.array(digest.DIGEST_VERSION + 1))
    digest.save(tmp_path / "bad.npz", bad)
    with pytest.raises(digest.DigestError, match="format version"):
        digest.load(tmp_path / "bad.npz")
    with pytest.raises(digest.DigestError, match="already a digest"):
        digest.make(d)


def test_digest_files_keep_every_bit_and_the_same_arrays_give_the_same_bytes(stored, tmp_path):
    d = digest.make(stored[0].metrics)
    d["a_scalar"], d["empty"] = np.array(0.25), np.zeros((0, 3), np.float32)
    digest.save(tmp_path / "a.npz", d)
    digest.save(tmp_path / "b.npz", d)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    back = digest.load(tmp_path / "a.npz")
    assert set(back) == set(d)
    for k, v in d.items():
        assert back[k].dtype == v.dtype and back[k].shape == v.shape, k
        assert np.array_equal(back[k], v, equal_nan=v.dtype.kind == "f"), k


def test_a_version_1_digest_is_read_as_its_version_2_subset(stored, tmp_path):
    """Version 1 kept every per-step series and both block statistics of each; reading one gives version 2."""
    r = stored[0]
    v2 = digest.make(r.metrics)
    v1 = dict(v2, digest_version=np.array(1))
    for key in ("loss", *digest.UNREAD):  # what version 1 also held
        x = np.asarray(r.metrics[key], dtype=float)
        v1.setdefault(key, M.block_mean(x, digest.STEP_STRIDE).astype(np.float32))
        mean, var = (M.block_mean(v, digest.STEP_STRIDE).astype(np.float32) for v in M.over_agents(x))
        v1.setdefault(f"{key}.agent_mean", mean)
        v1.setdefault(f"{key}.agent_var", var)
    with open(tmp_path / "v1.npz", "wb") as f:
        np.savez_compressed(f, **v1)  # version 1's writer
    got = digest.load(tmp_path / "v1.npz")
    assert set(got) == set(v2)
    assert all(np.array_equal(got[k], v2[k], equal_nan=v2[k].dtype.kind == "f") for k in v2)


def test_a_digest_missing_a_statistic_it_needs_is_refused(stored, tmp_path):
    d = digest.make(stored[0].metrics)
    del d["grad_norm_total.agent_var"]
    digest.save(tmp_path / "d.npz", d)
    with pytest.raises(digest.DigestError, match="grad_norm_total.agent_var is missing"):
        digest.load(tmp_path / "d.npz")


def test_stored_digest_of_another_version_is_made_again_from_the_metrics(stored, tmp_path):
    r = stored[0]
    (r.path / digest.DIGEST_FILE).rename(tmp_path / "kept.npz")
    try:
        digest.save(r.path / digest.DIGEST_FILE, {"digest_version": np.array(0)})
        np.testing.assert_array_equal(digest.of_result(r)["grad_norm_total"], digest.make(r.metrics)["grad_norm_total"])
    finally:
        (tmp_path / "kept.npz").replace(r.path / digest.DIGEST_FILE)


def test_report_without_digests_is_one_line_error(tmp_path, capsys):
    from study.cli import EXIT_USAGE, main

    assert main(["report", "--profile", "smoke", "--reports", str(tmp_path)]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert "no digests in" in err and "--export" in err and len(err.splitlines()) == 1


def test_runs_without_per_step_series_keep_their_full_metrics():
    m = {"qubits": np.array([2, 4]), "grad_norm": np.ones((2, 16)), "loss": np.zeros((2, 16))}
    d = digest.make(m)
    assert int(d["step_stride"]) == 1
    for key, value in m.items():
        np.testing.assert_array_equal(d[key], value)


def test_report_redraws_a_notebook_from_digests_without_a_store(tmp_path, capsys):
    from study.notebook import load
    from study.pipeline.executors import Execution, run_sweep
    from study.report import export, report

    results, reports = tmp_path / "results", tmp_path / "reports"
    sweep = load("barren_plateau", "smoke", {"device": "cpu"})
    run_sweep(sweep, Store(results), Execution(workers=0, progress=False))
    folder = reports / "smoke" / "digests"
    folder.mkdir(parents=True)
    (folder / "0123456789abcdef.npz").write_bytes(b"stale")  # a digest no sweep refers to any more
    index = json.loads(export("smoke", results, folder, ["barren_plateau"]).read_text())
    assert len(index["runs"]) == len(sweep.runs) and not index["missing"]
    assert not (folder / "0123456789abcdef.npz").exists()
    # Exporting another notebook (nothing stored for it) keeps the first one's digests.
    index = json.loads(export("smoke", results, folder, ["supervised"]).read_text())
    assert index["notebooks"] == ["barren_plateau", "supervised"] and len(index["runs"]) == len(sweep.runs)
    assert index["missing"] and all(m.startswith("supervised: ") for m in index["missing"])
    shutil.rmtree(results)  # a fresh clone: no results store
    # Exporting again from a store that did not survive keeps every digest already exported.
    before = {p.name: p.read_bytes() for p in folder.glob("*.npz")}
    index = json.loads(export("smoke", tmp_path / "new-store", folder, ["barren_plateau"]).read_text())
    assert len(index["runs"]) == len(sweep.runs) and not any(m.startswith("barren_plateau") for m in index["missing"])
    assert {p.name: p.read_bytes() for p in folder.glob("*.npz")} == before
    # A digest another notebook listed is still this run's: a run that moves between notebooks keeps it.
    entries = json.loads((folder / "index.json").read_text())
    for entry in entries["runs"].values():
        entry["notebooks"] = ["supervised"]
    (folder / "index.json").write_text(json.dumps(entries))
    index = json.loads(export("smoke", tmp_path / "new-store", folder, ["barren_plateau"]).read_text())
    assert len(index["runs"]) == len(sweep.runs) and {p.name: p.read_bytes() for p in folder.glob("*.npz")} == before
    served, info = digest.Digests(reports / "smoke" / "digests").serve(sweep)
    assert info["computed"] == 0 and info["cached"] == len(sweep.runs) == len(served)
    summary = report("smoke", reports=reports, notebooks=["barren_plateau"], progress=False)
    folder = reports / "smoke" / "figures" / "barren_plateau"
    assert json.loads((folder / "claims.json").read_text())
    assert json.loads((folder / "run_info.json").read_text())["source"] == "digests"
    assert (reports / "smoke" / "barren_plateau.html").exists() and "barren_plateau" in summary.read_text()
    assert not results.exists()
    assert not any(p.is_dir() for p in (reports / "smoke" / "digests").iterdir())  # nothing stored there
    # A notebook with no digest at all is listed with what to run, not failed inside its notebook.
    capsys.readouterr()
    summary = report("smoke", reports=reports, notebooks=["supervised"], progress=False).read_text()
    said = capsys.readouterr().out
    assert "supervised: not in this report yet: no digest in" in said and "FAILED" not in said
    assert "no digest in" in summary and "make run NOTEBOOK=supervised PROFILE=smoke" in summary
    assert "0 failed, 1 without digests (supervised)" in summary and "## Failed" not in summary
    from study.cli import EXIT_OK, main

    assert main(["report", "--profile", "smoke", "--reports", str(reports), "--notebook", "supervised"]) == EXIT_OK
    assert not (reports / "smoke" / "supervised.failed.ipynb").exists()


def test_missing_digests_name_the_folder_from_the_checkout_whatever_the_cwd(monkeypatch):
    from study.base.paths import project_root
    from study.pipeline.sweep import load_sweep

    root = project_root()
    monkeypatch.chdir(root / "notebooks")  # where Jupyter runs the notebooks
    sweep = load_sweep(root / "params" / "target_period.yaml", "smoke")
    with pytest.raises(digest.MissingDigests, match=r"no digest in reports/nothing-here/digests for any of"):
        digest.Digests(root / "reports" / "nothing-here" / "digests").counts(sweep)
