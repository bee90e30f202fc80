"""The paper's claims (SPEC S9) as checks computed from a run's own data.

Every check returns a :class:`Verdict`: the claim in words, the numbers behind
it and one of three outcomes. Checks are plain functions of metric arrays so
that they can be tested on synthetic data where the right verdict is known.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

Outcome = Literal["holds", "does not hold", "not enough data"]
HOLDS: Outcome = "holds"
FAILS: Outcome = "does not hold"
UNKNOWN: Outcome = "not enough data"


@dataclass(frozen=True)
class Verdict:
    """One row of a notebook's claims table."""

    claim: str  # the paper's statement, short
    outcome: Outcome
    evidence: str  # the numbers computed from this run, in words
    numbers: dict = field(default_factory=dict)  # the same numbers, machine-readable

    def row(self) -> dict:
        return {"claim": self.claim, "numbers": self.evidence, "verdict": self.outcome}


def verdict_table(verdicts: list[Verdict]):
    """A pandas DataFrame with columns claim, numbers, verdict (for notebooks and summary.md)."""
    import pandas as pd

    return pd.DataFrame([v.row() for v in verdicts], columns=["claim", "numbers", "verdict"])
