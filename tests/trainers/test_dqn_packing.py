"""Packing: configurations of one circuit structure trained as one stack equal their separate runs."""
from __future__ import annotations

import numpy as np
import pytest

from study.base.config import ConfigError, from_dict
from study.trainers import packing
from study.trainers.dqn import DQNRunConfig, train

MODEL = {"n_layers": 2, "precision": "complex128"}


def cfg(**kw) -> DQNRunConfig:
    base = {"env": "CartPole-v0", "agents": 2, "seed": 3, "dqn": {"episodes": 4}, "model": MODEL}
    for k, v in kw.items():
        base[k] = {**base[k], **v} if isinstance(v, dict) and k in base else v
    return from_dict(DQNRunConfig, base)


def members() -> tuple[DQNRunConfig, ...]:
    # Different C (1 and 5), gamma, learning rates, trainable groups, seeds and agent slices.
    return (
        cfg(),
        cfg(seed=4, dqn={"target_every": 5, "gamma": 0.9}),
        cfg(agents=1, first_agent=3, lr={"variational": 0.01, "output_scaling": 0.05}),
        cfg(model={**MODEL, "input_scaling": False, "output_scaling": False}, dqn={"target_every": 3}),
    )


def test_packed_members_equal_their_separate_runs():
    pack = packing.PackConfig(members())
    assert pack.agents == 7
    split = packing.split(pack, packing.execute(pack))
    for member, got in zip(pack.members, split, strict=True):
        alone = train(member)
        assert set(got) == set(alone)
        for key in ("returns", "lengths", "epsilon", "solved_episode", "agent_steps", "train_env_step"):
            np.testing.assert_array_equal(got[key], alone[key], err_msg=key)
        for key in ("loss", "grad_norm_total", "grad_norm_variational", "grad_norm_output_scaling"):
            assert got[key].shape == alone[key].shape
            np.testing.assert_allclose(got[key], alone[key], rtol=1e-9, atol=1e-12, err_msg=key)


def test_structure_key_ignores_per_agent_settings_only():
    a, b, c, d = members()
    assert len({packing.structure_key(m) for m in (a, b, c, d)}) == 1
    other = [cfg(dqn={"batch_size": 8}), cfg(model={**MODEL, "n_layers": 3}), cfg(env="Acrobot-v1", model={
        **MODEL, "observables": ["Z0", "Z1Z2", "Z3"]}), cfg(dqn={"update_every": 2})]
    assert len({packing.structure_key(m) for m in (a, *other)}) == 5
    with pytest.raises(ConfigError, match="members"):
        packing.PackConfig((a, other[0]))


def test_pack_config_round_trips_through_the_store(tmp_path):
    from study.base.config import to_dict
    from study.records.store import Store

    pack = packing.PackConfig(members()[:2])
    assert from_dict(packing.PackConfig, to_dict(pack)) == pack
    store = Store(tmp_path)
    from study.records.store import DQN_ARRAYS

    r = store.put("dqn_pack", pack, {name: np.zeros(2) for name in DQN_ARRAYS})
    assert store.get("dqn_pack", to_dict(pack)).key == r.key


UQC = {"family": "uqc_full", "n_qubits": 2, "n_layers": 3, "observables": ["Z0", "Z1"], "precision": "complex128"}


def test_entanglement_packs_per_agent_where_the_family_switches_it():
    on, off = cfg(model=UQC), cfg(seed=5, model={**UQC, "entanglement": False})
    assert packing.structure_key(on) == packing.structure_key(off)
    big = {**UQC, "n_qubits": 6}
    assert packing.structure_key(cfg(model=big)) != packing.structure_key(cfg(model={**big, "entanglement": False}))
    skolik = cfg(model={**MODEL, "entanglement": False})
    assert packing.structure_key(skolik) != packing.structure_key(cfg())


def test_packed_entanglement_on_and_off_equal_their_separate_runs():
    pack = packing.PackConfig((cfg(seed=5, model={**UQC, "entanglement": False}), cfg(model=UQC)))
    assert packing.settings(pack).entangled.tolist() == [False, False, True, True]
    for member, got in zip(pack.members, packing.split(pack, packing.execute(pack)), strict=True):
        alone = train(member)
        for key in ("returns", "lengths", "solved_episode", "train_env_step"):
            np.testing.assert_array_equal(got[key], alone[key], err_msg=key)
        np.testing.assert_allclose(got["loss"], alone["loss"], rtol=1e-9, atol=1e-12)
