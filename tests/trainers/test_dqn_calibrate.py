"""Shared wall-time calibration: timed repeats, busy-machine notes, error bands, every kind's estimate."""
from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from study.base import calibrate
from study.base.config import from_dict
from study.base.paths import project_root
from study.numerics import envs
from study.records import digest as digest_file
from study.trainers import dqn


def test_timing_best_median_and_cache():
    calls = []
    t = calibrate.time_call(lambda: calls.append(1), repeats=5, warmup=2)
    assert len(calls) == 7 and 0 <= t.best <= t.median and t.spread >= 0
    assert calibrate.cached(("test", 1), lambda: 3) == 3
    assert calibrate.cached(("test", 1), lambda: 4) == 3


@pytest.mark.parametrize("seconds, text", [(None, "?"), (4.25, "4.2 s"), (45, "45 s"), (720, "12 min"),
                                           (5400, "1 h 30 min"), (7199, "2 h 0 min"), (12_000, "3 h 20 min")])
def test_wall_times_read_as_people_write_them(seconds, text):
    assert calibrate.fmt_seconds(seconds) == text


def test_busy_machine_is_noticed_and_widens_the_band(monkeypatch):
    monkeypatch.setattr(calibrate, "_SPREADS", [])
    monkeypatch.setattr(calibrate, "cores", lambda: 2)
    monkeypatch.setattr(calibrate.os, "getloadavg", lambda: (0.5, 0.5, 0.5))
    quiet = calibrate.Estimate(100.0)
    assert quiet.note is None and (quiet.low, quiet.high) == pytest.approx((70, 130))
    monkeypatch.setattr(calibrate.os, "getloadavg", lambda: (6.0, 6.0, 6.0))
    calibrate._SPREADS.append(0.5)
    busy = calibrate.Estimate(100.0)
    assert "load average 6.0 on 2 cores" in busy.note and "50%" in busy.note
    assert busy.high == pytest.approx(130 * 3 * 1.5) and busy.low < quiet.low
    assert float(busy) == 100.0 and busy + 1 == 101.0
    again = pickle.loads(pickle.dumps(busy))
    assert (float(again), again.low, again.high, again.note) == (100.0, busy.low, busy.high, busy.note)
    assert "(" in busy.band()


def test_dqn_estimate_times_the_trainers_own_ticks():
    c = from_dict(dqn.DQNRunConfig, {"agents": 2, "dqn": {"episodes": 3}, "model": {"n_layers": 1}})
    est = dqn.estimate_seconds(c)
    assert isinstance(est, calibrate.Estimate) and est.low < est < est.high
    assert est == pytest.approx(dqn.tick_seconds(c) * 3 * 200 * envs.env_spec("CartPole-v0").episode_fraction)


def test_episode_fraction_is_what_the_reference_runs_measured():
    """The share of the time limit a stack's slowest agent plays, per environment, is the mean over the committed
    paper-profile stacks (one per pack, or per unpacked run) of max agent-steps / (episodes x time limit)."""
    stacks: dict[tuple[str, str], float] = {}  # (env, stack) -> its slowest agent's share
    for path in sorted((project_root() / "reports" / "paper" / "digests").glob("*.json")):
        digest = json.loads(path.read_text())
        if digest.get("kind") != "dqn":
            continue
        cfg = digest["config"]
        steps = digest_file.load(path.with_suffix(".npz"))["agent_steps"].max()
        share = float(steps / (cfg["dqn"]["episodes"] * envs.env_spec(cfg["env"]).max_steps))
        stack = (cfg["env"], digest["meta"].get("packed_in", digest["key"]))
        stacks[stack] = max(stacks.get(stack, 0.0), share)
    for env in envs.ENVS:
        values = [share for (e, _), share in stacks.items() if e == env]
        # 0.05: a share well inside the estimate's +-30% band, which new reference stacks may still move a little
        assert len(values) >= 5 and abs(np.mean(values) - envs.env_spec(env).episode_fraction) <= 0.05, (env, values)
