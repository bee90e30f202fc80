"""The real DQN kind through the sweep machinery: a params YAML profile, the local pool and a
Dask LocalCluster give the same numbers, and a second run is a cache hit."""
from __future__ import annotations

import numpy as np
import pytest

from study.base.paths import project_root
from study.pipeline.executors import Execution, run_sweep
from study.pipeline.sweep import load_sweep
from study.records.store import Store


@pytest.fixture(scope="module")
def sweep():
    # Two target periods of the Fig. 6 CartPole group, tiny: 1 agent, 2 episodes, 2 layers.
    s = load_sweep(project_root() / "params" / "target_period.yaml", "smoke",
                   {"agents": 1, "dqn.episodes": 2, "model.n_layers": 2})
    return [r for r in s.runs if r.config.env == "CartPole-v0"][:2]


def test_dask_local_cluster_equals_local_pool(sweep, tmp_path):
    distributed = pytest.importorskip("distributed")
    local = run_sweep(sweep, Store(tmp_path / "local"), Execution(workers=2, progress=False))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = run_sweep(sweep, Store(tmp_path / "dask"),
                           Execution(scheduler=cluster.scheduler_address, progress=False))
    assert remote.computed == 2
    for a, b in zip(local, remote):
        assert a.config == b.config
        for key in ("returns", "loss", "grad_norm_total", "solved_episode"):
            np.testing.assert_array_equal(a.metrics[key], b.metrics[key])
    again = run_sweep(sweep, Store(tmp_path / "local"), Execution(workers=2, progress=False))
    assert (again.cached, again.computed) == (2, 0)
    assert all(r.meta["versions"]["torch"] and r.meta["seed"] == r.config.seed for r in again)
