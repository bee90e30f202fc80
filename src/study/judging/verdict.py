"""Verdicts on the paper's claims (docs/study.md#s9): outcomes, thresholds, robustness, tables.

A claim check turns a run's own data into one :class:`Verdict` per part of a claim and per
environment. Every check is written over a leading resample axis: row 0 is the observed data,
rows 1.. are bootstrap resamples of the agents (drawn within each run, :class:`Resampler`), so one
vectorised evaluation gives both the outcome and its robustness, the fraction of resamples that
reach the same outcome ("holds (97%)").
"""
from __future__ import annotations

import dataclasses
import html
import math
import zlib
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Callable, Literal, Sequence

import numpy as np

Outcome = Literal["holds", "does not hold", "not enough data"]
HOLDS: Outcome = "holds"
FAILS: Outcome = "does not hold"  # the data speak against the claim
UNKNOWN: Outcome = "not enough data"  # the data cannot tell (too short, too few points, inconclusive)
OUTCOMES: tuple[Outcome, ...] = (HOLDS, FAILS, UNKNOWN)  # outcome codes 0, 1, 2 of the vectorised checks

# --------------------------------------------------------------------------- thresholds, with their reasons

PAPER_PROFILES = ("paper",)  # profiles that use the paper's settings; any other is marked as not
BOOTSTRAP_SEED = 0  # fixed: the same data give the same robustness on every machine
MIN_EPISODES = 20  # fewer episodes per agent than this: returns say nothing yet
MIN_TRAIN_STEPS = 300  # fewer training steps before the first stop: no gradient trend to read
MIN_SOLVE_EPISODES = 300  # shorter runs are not expected to meet the 100-episode solve rule
POWER = 0.8  # power figures: agents per arm for an 80% chance of clearing NOISE_Z
FRAGILE = 0.8  # a verdict fewer than 80% of the resamples reach is fragile: its cell says what would decide it
START_SHARE = 20  # the start of a curve is the mean of its first 1/20th
EDGE_SHARE = 0.05  # a curve's maximum in its first or last 5% is no interior peak: "still rising when cut"
PEAK_SPAN = 1.5  # the peak location is judged only on series that reach 1.5x the stated step
SPEARMAN_MIN_POINTS = 3  # a rank correlation over fewer points says nothing (its noise needs 4)
MIN_FIT_POINTS = 4  # exponential vs polynomial R^2 needs >= 2 residual degrees of freedom per line
# Barren-plateau decay rates per qubit of claim 8's global cost (McClean et al., Cerezo et al.): the
# gradient variance falls like 2^-n, its norm like 2^-n/2. Claim 9's "these gradients remain high"
# is read against them.
BP_RATE_VARIANCE = math.log(2.0)
BP_RATE_NORM = math.log(2.0) / 2
CI_LEVEL = 0.95  # confidence level of fitted slopes shown in the tables
SKOLIK_12Q_ACCURACY = 0.70  # claim 10, the paper's number: Skolik validation accuracy below 70% at 12 qubits


@dataclass(frozen=True)
class Thresholds:
    """Every threshold a rule reads, with its reason (docs/study.md#s9-judging). Frozen and passed by
    :func:`judging`: a sensitivity scan judges modified copies (``dataclasses.replace``) and never rewrites
    a module global. Field names are those of RANGES, the claims' ``uses`` and the docs."""

    # The one noise rule. Every comparison (two arms, a trend, a fitted slope, a value against a stated
    # number) counts only when its estimate lies more than NOISE_Z standard errors from the value it is
    # compared with: a two-sided normal test at the 5% level, the level the power figures use too. Within
    # NOISE_Z standard errors the comparison is "not enough data" (:func:`beyond`). The standard error of
    # a mean over agents is its ddof-1 sample SE; of a fitted slope, the least-squares SE; of a Spearman
    # rho over k points, Fieller's sqrt(1.06 / (k - 3)) on atanh(rho); of a statistic without a formula
    # (a peak over curves), the spread of its bootstrap resamples of the agents.
    NOISE_Z: float = 1.96
    # "learned", the line of claim 7's "capable of learning (sub-)optimal policies": halfway from random
    # play to the solve threshold, the point nearer solving than random play; an agent's final return is
    # compared with it under the noise rule. Used only where a sentence states a level, never for a contrast.
    LEARNED_GAP: float = 0.5
    # The equivalence margin of the absence sentences on returns ("no better than random guessing", "equal to
    # or even better than"): a share of the gap from random play to the solve threshold (CartPole-v0 about 17
    # returns, Acrobot-v1 about 40). Holds only when the interval lies inside it (:func:`within`, :func:`not_below`).
    EQUIV_SHARE: float = 0.1
    SOLVED_SHARE: float = 0.5  # "solves the environment": at least half of the agents meet the solve rule
    MAJORITY: float = 0.5  # "most settings" and per-environment curve votes: strictly more than half
    PEAK_DROP: float = 0.8  # a curve "rises then falls" when its start and end lie below 80% of its peak
    PEAK_WINDOW: float = 2.0  # "around the 10000 training-step mark": within a factor 2 of the stated step
    R2_MIN: float = 0.9  # a fit with a lower R^2 does not describe the decay (claim 8)
    R2_MARGIN: float = 0.02  # the polynomial fit beats the exponential one clearly when its R^2 is this much higher
    SAME_ORDER_RATIO: float = 10.0  # "a similar range of values": max/min over n of the gradient level below 10x
    # Claims 9 and 10's equivalence margin: the fitted log-slope in n within +-BP_RATE_SHARE x the barren-plateau rate.
    BP_RATE_SHARE: float = 1.0
    NO_DECAY_SHARE: float = 0.25  # claim 8 against "decays exponentially": below a quarter of the BP rate
    # Claim 10's equivalence margin on accuracy per qubit (a slope of -0.01 loses 0.1 over n = 2 to 12).
    ACCURACY_SLOPE_MARGIN: float = 0.01
    BOOTSTRAP_RESAMPLES: int = 1000  # resamples per verdict: a robustness of 97% is then known to about +-0.5%


DEFAULTS = Thresholds()
_JUDGING: ContextVar[Thresholds | None] = ContextVar("thresholds", default=None)


def th() -> Thresholds:
    """The thresholds the rules read now: DEFAULTS, or those of the innermost :func:`judging`."""
    return _JUDGING.get() or DEFAULTS


@contextmanager
def judging(thresholds: Thresholds):
    """Judge under ``thresholds`` in this thread or task only (a ContextVar, so scans may run at once)."""
    token = _JUDGING.set(thresholds)
    try:
        yield thresholds
    finally:
        _JUDGING.reset(token)


# Plausible range of every threshold a verdict reads, with its reason (docs/study.md#s9-judging). The
# report recomputes each row across its thresholds' ranges (:func:`with_sensitivity`); a row whose
# verdict flips inside a range is marked sensitive.
RANGES: dict[str, tuple[float, float, str]] = {
    "NOISE_Z": (1.645, 2.576, "two-sided 10% to 1% normal test"),
    "LEARNED_GAP": (0.25, 0.75, "a quarter to three quarters of the way from random play to solved"),
    "EQUIV_SHARE": (0.05, 0.2, "a twentieth to a fifth of the way from random play to solved"),
    "SOLVED_SHARE": (0.25, 0.75, "a quarter to three quarters of the agents"),
    "MAJORITY": (0.5, 2 / 3, "'most': more than half to two thirds"),
    "PEAK_DROP": (0.6, 0.9, "a fall to 60% to 90% of the peak"),
    "PEAK_WINDOW": (1.5, 3.0, "'around' 10k steps: within a factor 1.5 to 3"),
    "R2_MIN": (0.8, 0.95, "an R^2 that describes a decay"),
    "R2_MARGIN": (0.01, 0.05, "a clearly better fit"),
    "SAME_ORDER_RATIO": (5.0, 20.0, "'a similar range of values': 0.5x to 2x one order of magnitude"),
    "BP_RATE_SHARE": (0.25, 1.0, "a quarter of to the whole barren-plateau rate"),
    "NO_DECAY_SHARE": (0.1, 0.5, "a decay too slow to speak of: a tenth to half the barren-plateau rate"),
    "ACCURACY_SLOPE_MARGIN": (0.005, 0.02, "a loss of 0.05 to 0.2 accuracy over n = 2 to 12"),
}


def paper_settings(profile: str | None) -> bool:
    """True when ``profile`` runs the paper's own settings (None: unknown, treated as the paper's)."""
    return profile is None or profile in PAPER_PROFILES


def settings_note(profile: str | None) -> str | None:
    """The warning every table and summary header carries when the profile is not the paper's."""
    if paper_settings(profile):
        return None
    return (f"Profile {profile!r} is not the paper's settings: these verdicts check the pipeline on "
            "shortened runs, not the paper's claims.")


# --------------------------------------------------------------------------- the verdict


@dataclass(frozen=True)
class Part:
    """One sentence of the paper a row tests: the claim number, a short name, the sentence quoted, where
    it stands, the thresholds its rule reads, and whether it is this package's extension, not the paper's."""

    claim: str  # claim number of docs/study.md#s9, e.g. "4"
    short: str  # the part in a few words, for the table's claim column
    quote: str  # the paper's sentence, verbatim (LaTeX markup dropped)
    where: str  # its place in the paper: section and figure or table
    uses: tuple[str, ...] = ()  # thresholds of RANGES the rule reads (sensitivity)
    extension: bool = False  # True: the package's own test, not a sentence the paper states

    def decide(self, env: str, outcome_codes: np.ndarray, headline: str, details: dict,
               power: dict | None = None) -> "Verdict":
        return decide(self.claim, self.short, env, outcome_codes, headline, details, part_of=self, power=power)

    def unknown(self, env: str, reason: str, power: dict | None = None, **details) -> "Verdict":
        return unknown(self.claim, self.short, env, reason, part_of=self, power=power, **details)


@dataclass(frozen=True)
class Verdict:
    """One row of a claims table: one part of one claim, on one environment (or data setting)."""

    claim: str  # claim number of docs/study.md#s9, e.g. "4"
    part: str  # the paper's statement of this part, short
    env: str  # environment or data setting it was judged on ("" when it spans all)
    outcome: Outcome
    headline: str  # the short number(s) behind the outcome, for the table cell
    details: dict = field(default_factory=dict)  # every number, machine-readable (claims.json)
    robustness: float | None = None  # share of bootstrap resamples of agents with the same outcome
    quote: str = ""  # the paper's sentence this row tests
    where: str = ""  # where it stands in the paper
    extension: bool = False  # the package's own test, not the paper's claim
    uses: tuple[str, ...] = ()  # thresholds the rule reads
    power: dict | None = None  # comparison rows: effect, standard error, agents for 80% power (power())
    sensitivity: dict | None = None  # per threshold: where the verdict stands and flips (with_sensitivity)
    choice: str = ""  # the alternative this row is judged under ("": the reference's choices; docs/study.md#s11)

    @property
    def label(self) -> str:
        """The outcome with its robustness, e.g. "holds (97%)"."""
        return self.outcome if self.robustness is None else f"{self.outcome} ({self.robustness:.0%})"

    @property
    def sensitive(self) -> bool:
        """True when the verdict flips inside the documented range of one of its thresholds."""
        return any(s["sensitive"] for s in (self.sensitivity or {}).values())

    def notes(self) -> str:
        """Where the verdict flips, and, where it is undecided or fragile, its z and what would decide it."""
        bits = [sensitivity_text(self.sensitivity)] if self.sensitivity else []
        fragile = self.outcome == UNKNOWN or (self.robustness is not None and self.robustness < FRAGILE)
        if self.power and fragile:
            bits.append(power_text(self.power))
        return "; ".join(b for b in bits if b)

    def verdict_text(self) -> str:
        """The verdict cell: label, **sensitive** where it is, then the notes."""
        notes = self.notes()
        return self.label + (" **sensitive**" if self.sensitive else "") + (f"; {notes}" if notes else "")

    def row(self) -> dict:
        """Table row: claim (number, statement, environment), the paper's words, numbers, verdict."""
        where = f" [{self.env}]" if self.env else ""
        paper = f"\u201c{self.quote}\u201d ({self.where})" if self.quote else ""
        return {"claim": f"{self.claim}. {self.part}{where}", "paper": paper, "numbers": self.headline,
                "verdict": self.verdict_text()}

    def record(self, profile: str | None = None) -> dict:
        """claims.json entry: the row plus the outcome, robustness, quote, power, sensitivity and details."""
        return {**self.row(), "verdict": self.outcome, "verdict_label": self.label, "notes": self.notes(),
                "id": self.claim, "part": self.part, "env": self.env, "quote": self.quote, "where": self.where,
                "extension": self.extension, "robustness": self.robustness, "power": _plain(self.power),
                "sensitivity": _plain(self.sensitivity), "sensitive": self.sensitive, "choice": self.choice,
                "details": self.details,
                "profile": profile, "paper_settings": paper_settings(profile), "settings": settings_note(profile)}


def _from_part(part: Part | None) -> dict:
    if part is None:
        return {}
    return {"quote": part.quote, "where": part.where, "extension": part.extension, "uses": part.uses}


def unknown(claim: str, part: str, env: str, reason: str, *, part_of: Part | None = None,
            power: dict | None = None, **details) -> Verdict:
    """A "not enough data" row that names its reason (a part left out is never hidden)."""
    return Verdict(claim, part, env, UNKNOWN, reason, _plain({"reason": reason, **details}), None,
                   power=_plain(power), **_from_part(part_of))


def codes(holds: np.ndarray, fails: np.ndarray | bool = False) -> np.ndarray:
    """Outcome codes per resample: 0 where ``holds``, else 1 where ``fails``, else 2 (not enough data)."""
    holds, fails = np.asarray(holds, dtype=bool), np.asarray(fails, dtype=bool)
    return np.where(holds, 0, np.where(fails, 1, 2))


def decide(claim: str, part: str, env: str, outcome_codes: np.ndarray, headline: str, details: dict,
           part_of: Part | None = None, power: dict | None = None) -> Verdict:
    """A Verdict from per-resample outcome codes (row 0 observed): outcome and robustness."""
    c = np.atleast_1d(np.asarray(outcome_codes))
    robustness = float(np.mean(c[1:] == c[0])) if len(c) > 1 else None
    return Verdict(claim, part, env, OUTCOMES[int(c[0])], headline, _plain(details), robustness,
                   power=_plain(power), **_from_part(part_of))


def _plain(obj):
    """JSON-ready copy: arrays to lists, numpy scalars to Python numbers."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


# --------------------------------------------------------------------------- tables


class VerdictTable:
    """A claims table that never truncates a cell: plain text, HTML and Markdown renderings."""

    columns = ("claim", "paper", "numbers", "verdict")

    def __init__(self, verdicts: Sequence[Verdict], profile: str | None = None):
        import pandas as pd  # 0.7 s where study.compare is not loaded: only for a table

        self.verdicts = list(verdicts)
        self.note = settings_note(profile)
        self.frame = pd.DataFrame([v.row() for v in self.verdicts], columns=list(self.columns))

    def __len__(self) -> int:
        return len(self.verdicts)

    def __str__(self) -> str:
        rows = [list(self.columns)] + [[str(v) for v in row] for row in self.frame.itertuples(index=False)]
        widths = [max(len(r[i]) for r in rows) for i in range(len(self.columns) - 1)]
        body = "\n".join("  ".join([*(c.ljust(w) for c, w in zip(r, widths)), r[-1]]) for r in rows)
        return f"{self.note}\n{body}" if self.note else body

    __repr__ = __str__

    def _repr_html_(self) -> str:
        note = f"<p><b>{html.escape(self.note, quote=False)}</b></p>" if self.note else ""
        return note + self.frame.to_html(index=False, escape=True, max_cols=None, notebook=False)

    def to_markdown(self) -> str:
        """A Markdown table (pipes in cells escaped), with the settings note above it."""
        rows = self.frame.itertuples(index=False)
        cells = [[str(v).replace("|", "/").replace("\n", " ") for v in row] for row in rows]
        lines = ["| " + " | ".join(self.columns) + " |", "|" + "---|" * len(self.columns)]
        lines += ["| " + " | ".join(r) + " |" for r in cells]
        return "\n".join(([f"**{self.note}**", ""] if self.note else []) + lines)

    _repr_markdown_ = None  # HTML is the notebook rendering; to_markdown is for files


def verdict_table(verdicts: Sequence[Verdict], profile: str | None = None) -> VerdictTable:
    """The claims table of ``verdicts``; marked as not the paper's settings unless ``profile`` is."""
    return VerdictTable(verdicts, profile)


# --------------------------------------------------------------------------- bootstrap of agents


class Resampler:
    """Bootstrap weights of agents, drawn independently within each run, deterministic per key.

    ``weights(run, n)`` is (1 + resamples, n): row 0 is uniform (the observed data), every other row
    the multinomial counts of one resample divided by n. A run keeps its weights for every statistic
    of one verdict, so the statistics of one resample all come from the same agents. Each run's draw
    is seeded by (verdict key, run key), so it does not depend on which other runs the verdict reads,
    nor in which order (docs/study.md#s9).
    """

    def __init__(self, key: str, resamples: int | None = None, seed: int = BOOTSTRAP_SEED):
        resamples = th().BOOTSTRAP_RESAMPLES if resamples is None else resamples  # a scan judges with 0
        self.key, self.resamples, self.seed = key, resamples, seed
        self._cache: dict[tuple[str, int], np.ndarray] = {}

    def weights(self, run, n: int) -> np.ndarray:
        if (run.key, n) not in self._cache:
            rng = np.random.default_rng([self.seed, zlib.crc32(self.key.encode()), zlib.crc32(run.key.encode())])
            counts = rng.multinomial(n, np.full(n, 1.0 / n), size=self.resamples) if n > 0 else None
            observed = np.full((1, n), 1.0 / max(n, 1))
            self._cache[run.key, n] = observed if counts is None else np.vstack([observed, counts / n])
        return self._cache[run.key, n]


def wmean(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Weighted mean over agents (axis 0 of x) for every row of w (B, A): (B, *x.shape[1:]); NaNs skipped."""
    x = np.asarray(x, dtype=float)
    ok = ~np.isnan(x)
    flat, mask = np.where(ok, x, 0.0).reshape(len(x), -1), ok.reshape(len(x), -1).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (w @ flat) / (w @ mask)
    return out.reshape((len(w),) + x.shape[1:])


def wvar(w: np.ndarray, x: np.ndarray, ddof: int = 0) -> np.ndarray:
    """Weighted variance over agents (axis 0), as np.var(ddof) on the resampled agents: (B, ...)."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    mean = wmean(w, x)
    second = wmean(w, x**2)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.maximum(second - mean**2, 0.0) * (n / (n - ddof) if n > ddof else np.nan)


# --------------------------------------------------------------------------- statistics


def spearman(x: Sequence[float], y: np.ndarray) -> np.ndarray | float:
    """Spearman rank correlation of x (n,) with y (..., n), average ranks for ties.

    NaN where either side is constant or has fewer than SPEARMAN_MIN_POINTS values: a constant
    series carries no trend, so a check reads it as "not enough data", never as evidence.
    """
    from scipy.stats import rankdata  # 1.7 s (nothing else loads scipy): only when a trend is tested

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if len(x) < SPEARMAN_MIN_POINTS:
        return np.full(y.shape[:-1], np.nan) if y.ndim > 1 else float("nan")
    rx = rankdata(x) - (len(x) + 1) / 2
    ry = rankdata(y, axis=-1) - (len(x) + 1) / 2
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = (ry @ rx) / np.sqrt((ry**2).sum(-1) * (rx**2).sum())
    rho = np.where(np.isfinite(y).all(-1), rho, np.nan)
    return float(rho) if np.ndim(rho) == 0 else rho


@dataclass(frozen=True)
class LineFits:
    """Least-squares lines y = slope x + intercept for every row of Y: arrays of shape (B,)."""

    slope: np.ndarray
    intercept: np.ndarray
    r2: np.ndarray
    stderr: np.ndarray

    points: int  # k, the number of x values

    def ci(self, level: float = CI_LEVEL) -> tuple[np.ndarray, np.ndarray]:
        """Two-sided confidence interval of the slope (Student t with k - 2 degrees of freedom)."""
        half = self.half_width(level)
        return self.slope - half, self.slope + half

    def half_width(self, level: float = CI_LEVEL) -> np.ndarray:
        from scipy.stats import t  # 1.7 s: only when a fit's interval is asked for

        if self.points <= 2:
            return np.full_like(self.slope, np.inf)
        return t.ppf(0.5 + level / 2, self.points - 2) * np.where(np.isfinite(self.stderr), self.stderr, np.inf)


def linear_fits(x: Sequence[float], Y: np.ndarray) -> LineFits:
    """Closed-form least squares of every row of Y (B, k) (or one row (k,)) against x (k,)."""
    x = np.asarray(x, dtype=float)
    Y = np.atleast_2d(np.asarray(Y, dtype=float))
    k = len(x)
    if k < 2:
        raise ValueError("a fit needs at least two points")
    xc = x - x.mean()
    sxx = float(xc @ xc)
    with np.errstate(invalid="ignore", divide="ignore"):  # rows with inf (log of 0) give NaN fits
        slope = (Y - Y.mean(-1, keepdims=True)) @ xc / sxx
        intercept = Y.mean(-1) - slope * x.mean()
        resid = Y - (slope[:, None] * x + intercept[:, None])
        ss_res, ss_tot = (resid**2).sum(-1), ((Y - Y.mean(-1, keepdims=True)) ** 2).sum(-1)
        r2 = np.where(ss_tot > 0, 1.0 - ss_res / ss_tot, np.where(ss_res == 0, 1.0, 0.0))
        stderr = np.sqrt(ss_res / (k - 2) / sxx) if k > 2 else np.full_like(slope, np.nan)
    return LineFits(slope, intercept, r2, stderr, k)


# --------------------------------------------------------------------------- the noise rule and power


def beyond(estimate, se, against: float = 0.0) -> np.ndarray:
    """The noise rule per resample: +1 where ``estimate`` lies more than NOISE_Z standard errors above
    ``against``, -1 where as far below, 0 within the noise (and where either is NaN)."""
    d = np.asarray(estimate, dtype=float) - against
    margin = th().NOISE_Z * np.asarray(se, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.where(d > margin, 1, np.where(d < -margin, -1, 0))


def within(estimate, se, margin) -> np.ndarray:
    """The equivalence rule (two one-sided tests at NOISE_Z) per resample: +1 where estimate +- NOISE_Z se lies
    inside (-margin, margin), -1 where |estimate| exceeds the margin beyond the noise, 0 otherwise."""
    d, m = np.abs(np.asarray(estimate, dtype=float)), np.asarray(margin, dtype=float)
    half = th().NOISE_Z * np.asarray(se, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.where(d + half < m, 1, np.where(d - half > m, -1, 0))


def not_below(estimate, se, margin) -> np.ndarray:
    """Non-inferiority ("equal to or better than") per resample: +1 where estimate - NOISE_Z se lies above
    -margin, -1 where estimate + NOISE_Z se lies below it (worse by more than the margin), 0 otherwise."""
    return beyond(estimate, se, -np.asarray(margin, dtype=float))


def boot_se(x: np.ndarray) -> float:
    """Standard error of a statistic from its bootstrap resamples (rows 1..); NaN without resamples."""
    x = np.asarray(x, dtype=float)[1:]
    x = x[np.isfinite(x)]
    return float(np.std(x, ddof=1)) if len(x) > 1 else float("nan")


def rho_se(points: int) -> float:
    """Fieller's standard error of atanh(Spearman rho) over ``points`` values: sqrt(1.06 / (k - 3))."""
    return math.sqrt(1.06 / (points - 3)) if points > 3 else float("inf")


def rank_trend(x: Sequence[float], y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spearman rho of x with every row of y, and the noise rule on it (+1 rising, -1 falling, 0 neither):
    atanh(rho) against Fieller's standard error. A constant row (rho NaN) is 0."""
    rho = np.asarray(spearman(x, y), dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.arctanh(np.clip(rho, -1.0, 1.0))
    return rho, beyond(z, rho_se(len(x)))


def _z_power() -> float:
    return NormalDist().inv_cdf(POWER)


def power(effect: float, se: float, n: int, unit: str = "agents per arm", agents_help: bool = True,
          note: str = "") -> dict:
    """Power of one comparison from its own data: the effect, its standard error with ``n`` per arm,
    its z, and the n per arm that gives an 80% chance of clearing NOISE_Z (the SE falls like 1/sqrt(n)).
    ``agents_help`` False: the noise is not the agents' (a fit across n, a rank over few points), so
    more agents cannot decide it; ``note`` says what would."""
    effect, se = float(effect), float(se)
    z = effect / se if se > 0 and math.isfinite(se) else (math.inf if effect else float("nan"))
    noise_z = th().NOISE_Z
    out = {"effect": effect, "se": se, "z": z, "n": int(n), "unit": unit, "decided": bool(abs(z) > noise_z)}
    if agents_help and math.isfinite(z) and z != 0:
        out["n_for_power"] = int(math.ceil(n * ((noise_z + _z_power()) / abs(z)) ** 2))
    elif agents_help and math.isfinite(z):
        out["n_for_power"] = None  # no effect at all: no number of agents shows one
    if not agents_help:
        out["more_agents_help"] = False
    if note:
        out["note"] = note
    return out


def rank_power(rho: float, points: int, what: str = "values") -> dict:
    """Power of a Spearman trend over ``points`` values: more agents cannot help; the number of
    values the rank needs for 80% power at |rho| (Fieller's standard error)."""
    rho = float(rho)
    z = math.atanh(abs(rho)) if math.isfinite(rho) and abs(rho) < 1 else (math.inf if math.isfinite(rho) else rho)
    se = rho_se(points)
    out = {"effect": float(rho), "se": se, "z": math.copysign(z / se, rho) if z == z else z, "n": int(points),
           "unit": what, "more_agents_help": False, "decided": bool(z > th().NOISE_Z * se),
           "note": f"a rank over {points} {what.split(' of ')[-1] if ' of ' in what else 'values'}: more values, "
                   "not more agents, shrink its noise"}
    if math.isfinite(z) and z > 0:
        out["n_for_power"] = int(math.ceil(3 + 1.06 * ((th().NOISE_Z + _z_power()) / z) ** 2))
    return out


def weakest(powers: Sequence[dict]) -> dict | None:
    """The comparison that needs the most to decide, among the undecided ones if any (a row needs all)."""
    powers = [p for p in powers if p]
    if not powers:
        return None
    pool = [p for p in powers if not p.get("decided")] or powers
    return max(pool, key=lambda p: (p.get("n_for_power") is None and not p.get("decided"),
                                    p.get("n_for_power") or 0, -abs(p["z"]) if p["z"] == p["z"] else 0))


def power_text(p: dict) -> str:
    """Compact power cell: z and what would decide it ("z +1.32, 46 agents per arm for 80% power")."""
    z = p.get("z")
    bits = [f"z {z:+.2f}" if isinstance(z, float) and math.isfinite(z) else ""]
    need = p.get("n_for_power")
    if need is not None:
        bits.append(f"{need} {p['unit']} for 80% power")
    elif p.get("more_agents_help") is False:
        bits.append(p.get("note") or "more agents cannot decide it")
    return ", ".join(b for b in bits if b)


# --------------------------------------------------------------------------- threshold sensitivity

_MEMO: ContextVar[dict | None] = ContextVar("memo", default=None)  # inside with_sensitivity: threshold-free
# statistics computed once per scan; a ContextVar, so two scans in two threads keep their own


def memoized(key, compute: Callable):
    """compute(), cached under ``key`` while a sensitivity scan runs (never otherwise)."""
    memo = _MEMO.get()
    if memo is None:
        return compute()
    if key not in memo:
        memo[key] = compute()
    return memo[key]


SCAN_POINTS = 9  # grid points per documented range; flips are then located by bisection
BISECTIONS = 6  # bisection steps per flip: its value is known to 1/64 of a grid step


def row_keys(verdicts: Sequence[Verdict]) -> list[tuple]:
    """A key per row that tells apart the rows of one claim, part and environment (a decided row and the row
    of the pairs it left out; repeats by their order): the same row of two judgements gets the same key."""
    seen: dict[tuple, int] = {}
    keys = []
    for v in verdicts:
        k = (v.claim, v.part, v.env, "left_out" in v.details)
        seen[k] = seen.get(k, 0) + 1
        keys.append(k + (seen[k],))
    return keys


def records(verdicts: Sequence[Verdict], profile: str | None = None) -> list[dict]:
    """claims.json entries of ``verdicts``, each with its ``row`` key (:func:`row_keys`), by which a row judged
    under another choice names it (docs/study.md#s11)."""
    return [{**v.record(profile), "row": list(k)} for v, k in zip(verdicts, row_keys(verdicts))]


def with_sensitivity(check: Callable[[], list[Verdict]]) -> list[Verdict]:
    """check()'s verdicts, each with its sensitivity: per threshold it reads (Verdict.uses), the interval
    of the documented range (RANGES) over which its outcome stands, the values where it flips, and
    whether it flips inside the range (sensitive). Every other value is recomputed by check() itself."""
    token = _MEMO.set({} if _MEMO.get() is None else _MEMO.get())
    try:
        verdicts = check()
        keys = row_keys(verdicts)
        base = dict(zip(keys, (v.outcome for v in verdicts)))
        found: dict[tuple, dict] = {k: {} for k in keys}
        for name in sorted({u for v in verdicts for u in v.uses}):
            rows = [k for k, v in zip(keys, verdicts) if name in v.uses]
            for k, info in _scan(check, name, rows, base).items():
                found[k][name] = info
    finally:
        _MEMO.reset(token)
    return [dataclasses.replace(v, sensitivity=found[k] or None) for k, v in zip(keys, verdicts)]


def _scan(check: Callable, name: str, rows: list[tuple], base: dict) -> dict[tuple, dict]:
    lo, hi, why = RANGES[name]
    base_thresholds = th()
    default = getattr(base_thresholds, name)
    cache: dict[float, dict] = {}

    def at(value: float) -> dict:
        if value not in cache:  # the observed outcome only: no resamples
            with judging(dataclasses.replace(base_thresholds, **{name: value, "BOOTSTRAP_RESAMPLES": 0})):
                vs = check()
            cache[value] = dict(zip(row_keys(vs), (v.outcome for v in vs)))
        return cache[value]

    grid = sorted(set(np.linspace(lo, hi, SCAN_POINTS).round(6).tolist()) | {default})
    out = {}
    for k in rows:
        same = [at(g).get(k) == base[k] for g in grid]
        i = grid.index(default)
        a = i
        while a > 0 and same[a - 1]:
            a -= 1
        b = i
        while b < len(grid) - 1 and same[b + 1]:
            b += 1
        flips = []
        if a > 0:  # the outcome differs at grid[a - 1]: locate the flip between it and grid[a]
            x, y = grid[a - 1], grid[a]
            for _ in range(BISECTIONS):
                m = (x + y) / 2
                x, y = (x, m) if at(m).get(k) == base[k] else (m, y)
            flips.append({"side": "<=", "at": x, "to": at(x).get(k)})
        if b < len(grid) - 1:
            x, y = grid[b], grid[b + 1]
            for _ in range(BISECTIONS):
                m = (x + y) / 2
                x, y = (m, y) if at(m).get(k) == base[k] else (x, m)
            flips.append({"side": ">=", "at": y, "to": at(y).get(k)})
        stands = [flips[0]["at"] if a > 0 else lo, flips[-1]["at"] if b < len(grid) - 1 else hi]
        out[k] = {"value": default, "range": [lo, hi], "why": why, "stands": stands, "flips": flips,
                  "sensitive": bool(flips)}
    return out


def sensitivity_text(sens: dict) -> str:
    """Compact form: "flips at LEARNED_GAP <= 0.27"; thresholds without a flip in range are left out."""
    bits = [f"flips at {name} {f['side']} {f['at']:.3g}" for name, s in sens.items() for f in s["flips"]]
    return ", ".join(bits) if bits else "stable over its threshold ranges"
