"""`study verify` against a reference made on this machine: it matches, and it fails loudly on one damaged or
foreign digest. Small configurations of each run kind stand in for the paper's."""
from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from study import cli, verify
from study.base.paths import project_root
from study.pipeline.executors import Execution, run_sweep
from study.pipeline.specs import RunSpec
from study.records import digest
from study.records.store import Store
from study.report import export_run
from study.trainers.barren_plateau import BarrenPlateauConfig
from study.trainers.supervised import SupervisedConfig
from study.validate import fig3_config

EPISODES = 4


def specs() -> list[RunSpec]:
    dqn = fig3_config("CartPole-v0", episodes=8, agents=2)
    return [
        RunSpec("dqn", "CartPole-v0", {"run": "a"}, dqn),
        RunSpec("dqn", "CartPole-v0", {"run": "b"}, replace(dqn, seed=1)),
        RunSpec("barren_plateau", "global", {}, BarrenPlateauConfig(qubits=(2, 4, 6, 8), agents=40, chunk=16)),
        RunSpec("supervised", "two", {}, SupervisedConfig(qubits=(2, 4), models=2, epochs=7, n_samples=60,
                                                          families=("skolik_reuploading",))),
    ]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("verify")
    folder = root / "digests"
    folder.mkdir()
    all_specs = specs()
    results = run_sweep(all_specs, Store(root / "results"), Execution(workers=0, progress=False))
    runs = {digest.match_key(s.kind, s.config): export_run(folder, s, r) for s, r in zip(all_specs, results)}
    (folder / digest.INDEX_FILE).write_text(json.dumps({"runs": runs}))
    digest.write_manifest(folder)
    return folder, [(s.kind, k) for s, k in zip(all_specs, runs)]


def test_a_reference_made_here_matches_bit_for_bit(reference):
    folder, runs = reference
    lines: list[str] = []
    assert verify.verify(folder, tuple(runs), EPISODES, echo=lines.append)
    assert all(line.endswith(": matches") for line in lines), lines


def damaged_copy(reference, tmp_path, damage, sign=False):
    """A copy of the reference, damaged, and signed again where ``sign`` (a reference signed as it is)."""
    folder, runs = reference
    copy = tmp_path / "digests"
    shutil.copytree(folder, copy)
    damage(copy, [k for _, k in runs])
    if sign:
        digest.write_manifest(copy)
    return copy, runs


def test_a_foreign_result_fails_with_its_first_differing_episode(reference, tmp_path, capsys):
    def foreign(folder, keys):  # run b's digest under run a's name, its size recorded as if it belonged there
        shutil.copy(folder / f"{keys[1]}.npz", folder / f"{keys[0]}.npz")
        index = json.loads((folder / digest.INDEX_FILE).read_text())
        index["runs"][keys[0]]["bytes"] = (folder / f"{keys[0]}.npz").stat().st_size
        (folder / digest.INDEX_FILE).write_text(json.dumps(index))

    folder, runs = damaged_copy(reference, tmp_path, foreign, sign=True)
    code = cli.main(["verify", "--reference", str(folder), "--episodes", str(EPISODES)]
                    + [a for _, k in runs[:2] for a in ("--run", k)])
    out = capsys.readouterr().out.splitlines()
    assert code == cli.EXIT_FAILED
    assert "differs from episode 1" in out[0] and "computes as the reference's did" in out[0]
    assert out[1].endswith(": matches") and "FAILED" in out[-1]


@pytest.mark.parametrize("how", ["truncated", "config edited"])
def test_a_damaged_digest_fails(reference, tmp_path, how):
    def damage(folder, keys):
        if how == "truncated":
            path = folder / f"{keys[2]}.npz"
            path.write_bytes(path.read_bytes()[:100])
        else:
            path = folder / f"{keys[2]}.json"
            info = json.loads(path.read_text())
            info["config"]["agents"] = 39
            path.write_text(json.dumps(info))

    folder, runs = damaged_copy(reference, tmp_path, damage)
    assert "damaged or foreign reference" in verify.check(folder, "nb", runs[2][1], EPISODES).line
    lines: list[str] = []
    assert not verify.verify(folder, (runs[2], runs[1]), EPISODES, echo=lines.append)
    (line,) = lines  # the manifest names the file before anything is retrained
    assert f"{folder / runs[2][1]}." in line and "changed since the reference was signed" in line


def test_another_machine_is_compared_statistically(reference, tmp_path, monkeypatch):
    folder, runs = reference
    monkeypatch.setattr(verify, "same_machine", lambda meta: ["torch 0.0 there, 2.13 here"])
    bent = damaged_copy(reference, tmp_path, lambda f, keys: None)[0]
    path = bent / f"{runs[0][1]}.npz"
    arrays = digest.load(path)
    arrays["returns"] = arrays["returns"] + np.where(np.arange(arrays["returns"].shape[1]) == 2, 1.0, 0.0)
    digest.save(path, arrays)
    index = json.loads((bent / digest.INDEX_FILE).read_text())
    index["runs"][runs[0][1]]["bytes"] = path.stat().st_size
    (bent / digest.INDEX_FILE).write_text(json.dumps(index))
    result = verify.check(bent, "nb", runs[0][1], EPISODES)
    assert result.ok and "differs from episode 3" in result.line and "another machine (torch 0.0" in result.line
    assert "statistically equivalent, Mann-Whitney over 2 agents p = " in result.line


def test_the_default_sample_is_in_the_committed_reference():
    """Each run `make verify` samples is a committed digest of its notebook's paper sweep."""
    folder = project_root() / "reports" / "paper" / "digests"
    index = json.loads((folder / digest.INDEX_FILE).read_text())["runs"]
    for notebook, key in verify.SAMPLE:
        assert (folder / f"{key}.npz").is_file() and notebook in index[key]["notebooks"], (notebook, key)
