"""One configuration, one result (docs/study.md#s4-layout): a paper configuration's agents compute the same bits
alone, in a pack with other C, trainable groups and CZ ring, as agent shards, resumed from a checkpoint, and on
the pool and Dask, over 200 CartPole episodes in complex64 (long enough for one rounding difference to change a
trajectory). The paper configurations used learn slowly at first, so their 200 episodes stay short."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from same_metrics import assert_same

from study.pipeline.executors import Execution, run_sweep
from study.pipeline.specs import RunSpec
from study.pipeline.sweep import load_sweep
from study.records.checkpoint import Checkpoint
from study.records.store import Store
from study.trainers import packing
from study.trainers.dqn import train
from study.validate import fig3_config

pytestmark = pytest.mark.slow
EPISODES = 200


def paper_config(notebook: str, first_agent: int = 0, agents: int = 2, **want):
    """Agents first_agent.. of the paper-profile run of params/<notebook>.yaml whose model has the settings
    ``want``, cut to EPISODES episodes (agents chosen among the reference's shortest first 200 episodes)."""
    from study.base.paths import project_root

    runs = [r.config for r in load_sweep(project_root() / "params" / f"{notebook}.yaml", "paper").runs
            if r.config.env == "CartPole-v0" and all(getattr(r.config.model, k) == v for k, v in want.items())]
    (c,) = runs
    return replace(c, first_agent=first_agent, agents=agents, dqn=replace(c.dqn, episodes=EPISODES))


SKOLIK = dict(family="skolik_reuploading", input_scaling=True, output_scaling=False)  # scaling_ablation
UQC = dict(family="uqc_partial", n_qubits=4, entanglement=False)  # entanglement


@pytest.fixture(scope="module")
def skolik():
    c = paper_config("scaling_ablation", first_agent=1, **SKOLIK)
    return c, train(c)


def test_the_run_learns_over_the_compared_episodes(skolik):
    c, alone = skolik
    assert np.isfinite(alone["returns"]).all() and alone["returns"].shape == (2, EPISODES)
    assert alone["loss"].shape[1] > 2000  # thousands of updates: a rounding difference would have shown


def test_pack_with_other_C_and_trainable_groups_equals_alone(skolik):
    c, alone = skolik
    target_period = replace(fig3_config("CartPole-v0", EPISODES, agents=1), first_agent=6,
                            dqn=replace(c.dqn, target_every=2500))  # both scalings, C = 2500
    fixed = replace(c, first_agent=2, agents=1, model=replace(c.model, input_scaling=False))  # no group trains
    pack = packing.PackConfig((target_period, c, fixed))
    got = packing.split(pack, packing.execute(pack))[1]
    assert_same(got, alone)


def test_pack_with_the_ring_on_and_off_equals_alone():
    c = paper_config("entanglement", first_agent=4, agents=1, **UQC)  # alone: a lone agent, as a 1-agent shard
    ring = replace(c, first_agent=0, model=replace(c.model, entanglement=True),
                   lr=replace(c.lr, variational=1e-6, input_scaling=1e-6))  # the ring on, learning slowly
    pack = packing.PackConfig((ring, c))
    assert packing.settings(pack).entangled is not None  # one stack, the ring switched per agent
    assert_same(packing.split(pack, packing.execute(pack))[1], train(c))


class _Killed(Exception):
    pass


class _KillAfterSave(Checkpoint):
    """Saves once after ``at`` environment steps of the stack, then stops the run as a kill would."""

    def __init__(self, path, at: int):
        super().__init__(path, interval_s=1e9)
        self.at = at

    def tick(self, stack) -> None:
        if not self.saves and stack.state.total_steps >= self.at:
            self.save(stack)
            raise _Killed


def test_resumed_from_a_checkpoint_equals_uninterrupted(skolik, tmp_path):
    c, alone = skolik
    ck = tmp_path / "checkpoint.pt"
    with pytest.raises(_Killed):
        train(c, checkpoint=_KillAfterSave(ck, at=int(alone["agent_steps"].sum()) // 2))
    assert_same(train(c, checkpoint=Checkpoint(ck, interval_s=1e9)), alone)


@pytest.mark.parametrize("executor", ["pool", "dask"])
def test_one_agent_shards_on_the_pool_and_dask_equal_the_stack(skolik, tmp_path, executor):
    c, alone = skolik
    k = 0 if executor == "pool" else 1
    shard = replace(c, first_agent=c.first_agent + k, agents=1)
    spec = RunSpec(kind="dqn_shard", group="CartPole-v0", tags={}, config=shard)
    if executor == "pool":
        (r,) = run_sweep([spec], Store(tmp_path), Execution(workers=1, progress=False))
    else:
        distributed = pytest.importorskip("distributed")
        with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                      dashboard_address=None) as cluster:
            (r,) = run_sweep([spec], Store(tmp_path), Execution(scheduler=cluster.scheduler_address, progress=False))
    assert_same(dict(r.metrics), alone, slice(k, k + 1))


def test_torch_threads_do_not_change_the_bits():
    import torch

    c = paper_config("scaling_ablation", **SKOLIK)
    c = replace(c, dqn=replace(c.dqn, episodes=30))
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = train(c)
        torch.set_num_threads(2)
        assert_same(train(c), one)
    finally:
        torch.set_num_threads(before)


def test_first_episodes_do_not_depend_on_the_total():
    """What `make verify` relies on: a run cut to K episodes is the first K episodes of the full run."""
    c = paper_config("scaling_ablation", agents=1, **SKOLIK)
    short, longer = (train(replace(c, dqn=replace(c.dqn, episodes=m))) for m in (10, 20))
    assert np.array_equal(short["returns"], longer["returns"][:, :10])
    n = short["loss"].shape[1]
    assert np.array_equal(short["loss"], longer["loss"][:, :n])
