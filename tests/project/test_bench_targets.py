"""benchmarks/targets.py judges a benchmark record: met, missed by a factor, or not measured."""
from benchmarks import targets


def _record(fast_speedup: float, over_matmul: float) -> dict:
    row = lambda arithmetic, speedup: {"env": f"CartPole-v0 Fig. 3 sweep packed, {arithmetic}",  # noqa: E731
                                       "agents": 40, "speedup": speedup}
    return {"dqn": {"rows": [row("fast", fast_speedup), row("exact", 230.0),
                             {"env": "CartPole-v0 Fig. 3 sweep packed, fast", "agents": 80, "speedup": 999.0}]},
            "circuits": {"matmul_share": [{"case": "acrobot_12q", "arithmetic": "fast",
                                           "step_over_matmul": over_matmul}]}}


def _verdicts(record: dict) -> dict[str, str]:
    return {r["target"]: r["verdict"] for r in targets.judge(record)}


def test_each_target_reads_its_own_row_and_bound():
    v = _verdicts(_record(fast_speedup=300.0, over_matmul=1.2))
    loop_fast, loop_exact, step, step_c1, cli = (t.what for t in targets.TARGETS)
    assert v[loop_fast].startswith("missed by 1.33x: ")  # 400 / 300, not the 80-agent row's 999
    assert v[loop_exact] == "met"
    assert v[step] == "met"
    assert v[step_c1] == v[cli] == "not measured in this record"


def test_an_upper_bound_is_missed_by_measured_over_bound():
    v = _verdicts(_record(fast_speedup=500.0, over_matmul=1.95))
    assert v[targets.TARGETS[0].what] == "met"
    assert v[targets.TARGETS[2].what].startswith("missed by 1.50x: ")
