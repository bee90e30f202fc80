"""The speed targets of docs/performance.md, judged on one benchmark record (what `make bench` prints last).

Each target names the benchmark row it reads and the bound; :func:`judge` says, for every target, what was
measured, whether it is met, and by how much it is missed, with the reason docs/performance.md gives for a miss.
A target whose row the record lacks (its benchmark was not run) says so instead of a verdict.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class Target:
    """One bound on one measured number of a benchmark record."""

    what: str  # the target as docs/performance.md states it
    read: Callable[[dict], float | None]  # the measured number from the record, None when it lacks the row
    bound: float  # the number the measurement must reach
    at_least: bool  # True: measured >= bound is met; False: measured <= bound is met
    why: str  # what docs/performance.md gives as the reason when it is missed


def _row(record: dict, bench: str, table: str, **match) -> dict | None:
    rows = record.get(bench, {}).get(table, [])
    return next((r for r in rows if all(r.get(k) == v for k, v in match.items())), None)


def _speedup(env: str) -> Callable[[dict], float | None]:
    def read(record: dict) -> float | None:
        row = _row(record, "dqn", "rows", env=env, agents=40)
        return None if row is None else float(row["speedup"])
    return read


def _over_matmul(case: str, arithmetic: str) -> Callable[[dict], float | None]:
    def read(record: dict) -> float | None:
        row = _row(record, "circuits", "matmul_share", case=case, arithmetic=arithmetic)
        return None if row is None else float(row["step_over_matmul"])
    return read


_CHAIN_WHY = ("the matmuls are already real products on the (re, im) view; the rest is elementwise passes over the "
              "2^12 x B state (each layer's phases, the squares of the expectations, the backward's products and "
              "angle gradients) that eager torch cannot fuse into them (docs/performance.md#the-fast-arithmetic)")
TARGETS = (
    Target("packed Fig. 3 CartPole loop, 40 agents, fast: >= 400x PennyLane",
           _speedup("CartPole-v0 Fig. 3 sweep packed, fast"), 400.0, True,
           "a tick is still some hundred small ops on tiny tensors: the layer matrices are built from the angles "
           "through autograd (its own backward nodes, mostly theirs, are about a fifth of the loop), then the "
           "per-sample sines and cosines and the action forward (docs/performance.md#the-fast-arithmetic)"),
    Target("packed Fig. 3 CartPole loop, 40 agents, exact: >= 220x PennyLane",
           _speedup("CartPole-v0 Fig. 3 sweep packed, exact"), 220.0, True,
           "the reference's arithmetic builds its 16 x 16 layer matrices from broadcast complex 2 x 2 products, "
           "forward and backward, the same ops at any stack size; 80 agents a stack pass it "
           "(docs/performance.md#speed-against-pennylane)"),
    *(Target(f"12-qubit {what} training step, 10 agents, fast: <= 1.3x its matmul time",
             _over_matmul(case, "fast"), 1.3, False, _CHAIN_WHY)
      for what, case in (("Acrobot", "acrobot_12q"), ("CartPole (C = 1)", "cartpole_12q_c1"))),
    Target("python -m study --help: under 1 s", lambda r: r.get("cli", {}).get("help_median_s"), 1.0, False,
           "the command line imports more than argparse and its parsers"),
)


def judge(record: dict, targets: tuple[Target, ...] = TARGETS) -> list[dict]:
    """One row per target: the measurement, met or missed (and by what factor), and why when missed."""
    rows = []
    for t in targets:
        got = t.read(record)
        if got is None:
            rows.append(dict(target=t.what, measured="not run", verdict="not measured in this record"))
            continue
        met = got >= t.bound if t.at_least else got <= t.bound
        factor = t.bound / got if t.at_least else got / t.bound
        verdict = "met" if met else f"missed by {factor:.2f}x: {t.why}"
        rows.append(dict(target=t.what, measured=round(got, 2), verdict=verdict))
    return rows
