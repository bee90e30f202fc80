"""Checkpoints within a DQN run: a run killed midway resumes and ends with the same metrics."""
from __future__ import annotations

import numpy as np
import pytest
from dying import DiesAfter, Killed  # the tests folder is on sys.path (conftest.py)

from study.base.config import from_dict
from study.records import checkpoint
from study.records.store import Store
from study.trainers.dqn import DQNRunConfig, train


def cfg(**kw) -> DQNRunConfig:
    base = {"env": "CartPole-v0", "agents": 2, "seed": 5, "dqn": {"episodes": 6, "target_every": 7},
            "model": {"n_layers": 2}}
    return from_dict(DQNRunConfig, {**base, **kw})


def assert_same_metrics(a, b):
    assert set(a) == set(b)
    for key in a:
        if key != "wall_seconds":
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.parametrize("env", ["CartPole-v0", "Acrobot-v1"])
def test_killed_run_resumes_to_the_same_metrics(tmp_path, env):
    extra = {} if env == "CartPole-v0" else {
        "dqn": {"episodes": 2, "target_every": 3, "buffer_size": 50},
        "model": {"n_layers": 1, "observables": ["Z0", "Z1Z2", "Z3"], "rescaling": "expectation"}}
    c = cfg(env=env, **extra)
    whole = train(c)
    path = tmp_path / "ck.pt"
    for n in (1, 40):  # killed at its first tick, then again midway through the resumed run
        with pytest.raises(Killed):
            train(c, checkpoint=DiesAfter(path, n))
        assert path.is_file()
    resumed, shown = checkpoint.Checkpoint(path, interval_s=1e9), []
    out = train(c, checkpoint=resumed, progress=lambda done, total, **postfix: shown.append(postfix))
    assert_same_metrics(whole, out)
    assert out["wall_seconds"] > 0
    assert shown and all(p.get("resumed_at_episode", -1) >= 0 for p in shown), "the bar says it resumed"


def test_executor_checkpoint_lives_in_the_store_and_goes_when_the_run_is_done(tmp_path, monkeypatch):
    c = cfg(agents=1, dqn={"episodes": 2})
    path = checkpoint.path_for(tmp_path, "dqn", c)
    assert path.is_relative_to(tmp_path / checkpoint.PARTIAL_DIR)
    seen = []

    def execute(config, progress):
        ck = checkpoint.current()
        ck.interval_s = 0.0
        out = train(config, progress)
        seen.append(path.is_file())
        return out

    checkpoint.checkpointed(tmp_path, "dqn", c, execute)
    assert seen == [True] and not path.parent.exists()
    assert checkpoint.current() is None
    with pytest.raises(Killed):
        checkpoint.checkpointed(tmp_path, "dqn", c,
                                lambda config, progress: train(config, checkpoint=DiesAfter(path, 3)))
    assert path.is_file()  # kept for the rerun
    assert list(Store(tmp_path).results()) == []  # never read as a result


def test_a_resumed_run_says_so_in_its_meta(tmp_path):
    """Its meta's start and wall time are the last process's part only, so the meta marks it as resumed."""
    from study.pipeline.tasks import Task, run_task
    from study.records.kinds import KINDS

    c = cfg(agents=1, dqn={"episodes": 3})
    task = lambda root: Task(0, "dqn", KINDS["dqn"], c, str(root), "one agent", 1, "local")  # noqa: E731
    path = checkpoint.path_for(tmp_path / "killed", "dqn", c)
    with pytest.raises(Killed):
        checkpoint.checkpointed(tmp_path / "killed", "dqn", c,
                                lambda config, progress: train(config, checkpoint=DiesAfter(path, 5)))
    for root, resumed in ((tmp_path / "killed", True), (tmp_path / "fresh", False)):
        run_task(task(root))
        assert Store(root).get("dqn", c).meta.get("resumed", False) is resumed


@pytest.mark.parametrize("kind", ["supervised", "barren_plateau"])
def test_item_loops_resume_after_their_last_saved_item(tmp_path, monkeypatch, kind):
    from study.trainers import barren_plateau, supervised

    if kind == "supervised":
        module, fn = supervised, "train"
        c = from_dict(supervised.SupervisedConfig, {"qubits": [2, 4], "models": 2, "epochs": 2, "n_samples": 60})
    else:
        module, fn = barren_plateau, "first_step_gradients"
        c = from_dict(barren_plateau.BarrenPlateauConfig, {"qubits": [2, 4], "agents": 4, "chunk": 2})
    whole = module.execute(c)
    real, calls = getattr(module, fn), []

    def dies_at_third(*args, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise Killed
        return real(*args, **kw)

    monkeypatch.setattr(module, fn, dies_at_third)
    with pytest.raises(Killed), checkpoint.running(tmp_path, kind, c, interval_s=0.0):
        module.execute(c)
    calls.clear()
    with checkpoint.running(tmp_path, kind, c, interval_s=0.0):
        resumed = module.execute(c)
    assert len(calls) == 2  # four items, two of them done before the kill
    assert set(resumed) == set(whole)
    for key in whole:
        np.testing.assert_array_equal(resumed[key], whole[key], err_msg=key)
