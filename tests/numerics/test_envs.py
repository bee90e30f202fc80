"""The stacked environments (study.numerics.envs.StackedEnvs) against gymnasium: the same bits, agent by agent.

Each check steps a random subset of the agents with random actions, as the trainer's lockstep does once agents
finish, resets an agent as soon as its episode ends, and compares observations (bit for bit, float32),
rewards, terminations and truncations with one gymnasium environment per agent seeded alike."""
from __future__ import annotations

import numpy as np
import pytest

from study.numerics.envs import STACKS, env_state, make_env, make_stack, set_env_state
from study.records.checkpoint import read_file, write_file


def play(env_id: str, seeds: list[int], steps: int, seed: int = 0, gyms=None, stack=None) -> tuple[int, int]:
    """Step both sides ``steps`` times; returns (resets by termination, resets by the time limit)."""
    if gyms is None:
        gyms = [make_env(env_id) for _ in seeds]
        first = np.stack([e.reset(seed=s)[0] for e, s in zip(gyms, seeds, strict=True)])
        stack = make_stack(env_id, seeds)
        assert np.array_equal(first.view(np.uint32), stack.first_obs().view(np.uint32))
    rng, A, n_actions = np.random.default_rng(seed), len(gyms), gyms[0].action_space.n
    ends = [0, 0]
    for t in range(steps):
        idx = np.sort(rng.choice(A, size=rng.integers(1, A + 1), replace=False)) if A > 1 else np.arange(1)
        actions = rng.integers(n_actions, size=len(idx))
        want = [gyms[k].step(int(a)) for k, a in zip(idx, actions, strict=True)]
        obs, rewards, terms, truncs = stack.step(idx, actions)
        expected = np.stack([w[0] for w in want])
        assert obs.dtype == expected.dtype == np.float32
        assert np.array_equal(obs.view(np.uint32), expected.view(np.uint32)), f"step {t}"
        assert np.array_equal(rewards, [w[1] for w in want]), f"step {t}"
        assert np.array_equal(terms, [w[2] for w in want]) and np.array_equal(truncs, [w[3] for w in want]), t
        for j, k in enumerate(idx):
            if terms[j] or truncs[j]:
                ends[0 if terms[j] else 1] += 1
                assert np.array_equal(stack.reset(k).view(np.uint32), gyms[k].reset()[0].view(np.uint32))
    return ends[0], ends[1]


@pytest.mark.parametrize("seeds", [[0], [7, 8, 9], list(range(100, 116))])
def test_cartpole_stack_reproduces_gymnasium(seeds):
    terminated, truncated = play("CartPole-v0", seeds, 1500, seed=len(seeds))
    assert terminated >= 5  # random actions end CartPole episodes by termination within tens of steps


@pytest.mark.parametrize("seeds", [[0], [7, 8, 9], list(range(100, 116))])
def test_acrobot_stack_reproduces_gymnasium(seeds):
    _, truncated = play("Acrobot-v1", seeds, 1200, seed=len(seeds))
    assert truncated >= 1  # the 500-step time limit


def test_acrobot_swing_up_terminates_alike():
    # A bang-bang policy against the first link's velocity swings the acrobot up: episodes end by termination too.
    gym, stack = make_env("Acrobot-v1"), make_stack("Acrobot-v1", [5])
    obs = gym.reset(seed=5)[0]
    ends = 0
    for _ in range(2000):
        a = 0 if obs[4] >= 0 else 2
        o, r, term, trunc, _ = gym.step(a)
        o2, r2, term2, trunc2 = stack.step(np.arange(1), np.array([a]))
        assert np.array_equal(o2[0].view(np.uint32), o.view(np.uint32))
        assert (r, term, trunc) == (r2[0], term2[0], trunc2[0])
        obs = o
        if term or trunc:
            ends += term
            obs = gym.reset()[0]
            assert np.array_equal(stack.reset(0), obs)
    assert ends >= 20  # about 80 steps an episode


@pytest.mark.parametrize("env_id", list(STACKS))
def test_stack_state_saved_as_data_and_taken_over_from_gymnasium(env_id, tmp_path):
    # A checkpoint keeps each agent's environment as plain data (read back with weights_only=True); one written
    # before the stacks holds gymnasium's env_state, which a stack takes over mid-episode.
    seeds = [3, 4, 5, 6]
    gyms = [make_env(env_id) for _ in seeds]
    for e, s in zip(gyms, seeds, strict=True):
        e.reset(seed=s)
    stack = make_stack(env_id, seeds)
    play(env_id, seeds, 37, gyms=gyms, stack=stack)  # both sides mid-episode now
    write_file(tmp_path / "a.pt", None, stack.agent_states())
    saved = make_stack(env_id, [0, 0, 0, 0])
    saved.load_agent_states(read_file(tmp_path / "a.pt"))
    write_file(tmp_path / "b.pt", None, [env_state(e) for e in gyms])
    taken = make_stack(env_id, [0, 0, 0, 0])
    taken.load_agent_states(read_file(tmp_path / "b.pt"))
    for i, other in enumerate((saved, taken)):
        twins = [make_env(env_id) for _ in seeds]
        for e, g in zip(twins, gyms, strict=True):
            e.reset(seed=0)
            set_env_state(e, env_state(g))
        play(env_id, seeds, 600, seed=i, gyms=twins, stack=other)
    with pytest.raises(ValueError, match="3 agents"):
        saved.load_agent_states(stack.agent_states()[:3])
