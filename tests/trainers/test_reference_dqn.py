"""The readable single-agent DQN (study.trainers.reference_dqn) is the oracle of the lockstep stack: agent k of a
multi-agent ``Stack`` has the same bits, every metric array, as ``train_agent(config, k)`` alone."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from study.base.config import from_dict
from study.trainers.dqn import DQNRunConfig, train
from study.trainers.reference_dqn import Replay, train_agent


def cfg(**kw) -> DQNRunConfig:
    base = {"env": "CartPole-v0", "agents": 3, "seed": 3, "dqn": {"episodes": 4}, "model": {"n_layers": 2}}
    for k, v in kw.items():
        base[k] = {**base.get(k, {}), **v} if isinstance(v, dict) else v
    return from_dict(DQNRunConfig, base)


def assert_agent(stack: dict, k: int, alone: dict) -> None:
    """Row k of the stack's metrics equals the lone agent's, bit for bit; series to the agent's own length."""
    for key, value in alone.items():
        got = np.asarray(stack[key][k])
        if value.ndim:
            assert np.isnan(got[len(value):]).all(), f"{key}: the stack has more steps for agent {k}"
            got = got[: len(value)]
        assert got.shape == value.shape, key
        assert np.array_equal(got, value, equal_nan=got.dtype.kind == "f"), f"{key} of agent {k} differs"
    assert set(stack) - set(alone) == {"wall_seconds"}


CASES = {
    "C = 1": cfg(dqn={"episodes": 3}),  # the target is the online network: one forward of s and s'
    "C = 3, input scaling fixed, batch 4, update every 2": cfg(dqn={"target_every": 3, "batch_size": 4,
                                                                    "update_every": 2},
                                                               model={"input_scaling": False}),
    "UQC with the ring, complex128, C = 10": cfg(agents=2, dqn={"target_every": 10},
                                                 model={"family": "uqc_full", "n_qubits": 2, "entanglement": True,
                                                        "observables": ["Z0", "Z1"], "precision": "complex128"}),
}


@pytest.mark.parametrize("name", CASES)
def test_agent_k_of_a_stack_is_the_reference_agent(name):
    config = CASES[name]
    stack = train(config)
    for k in range(config.agents):
        assert_agent(stack, k, train_agent(config, k))


def test_a_shard_is_its_agent_from_the_first_agent_on():
    config = cfg(first_agent=5, agents=1, dqn={"episodes": 2})
    assert_agent(train(config), 0, train_agent(config))  # agent 5 of the run, alone


def test_replay_is_fifo_and_samples_its_slots():
    replay = Replay(3)
    for i in range(5):
        replay.add((torch.tensor(float(i)),))
    assert [t[0] for t in replay.slots] == [3.0, 4.0, 2.0]  # 0 and 1 went first
    (s,) = replay.sample(np.array([2, 0]))
    assert s.tolist() == [2.0, 3.0]
