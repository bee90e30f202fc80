"""Verdicts on the paper's claims (docs/study.md#s9): outcomes, thresholds, robustness, tables.

A claim check turns a run's own data into one :class:`Verdict` per part of a claim and per
environment. Every check is written over a leading resample axis: row 0 is the observed data,
rows 1.. are bootstrap resamples of the agents (drawn within each run, :class:`Resampler`), so one
vectorised evaluation gives both the outcome and its robustness, the fraction of resamples that
reach the same outcome ("holds (97%)").
"""
from __future__ import annotations

import html
import math
import zlib
from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np

Outcome = Literal["holds", "does not hold", "not enough data"]
HOLDS: Outcome = "holds"
FAILS: Outcome = "does not hold"  # the data speak against the claim
UNKNOWN: Outcome = "not enough data"  # the data cannot tell (too short, too few points, inconclusive)
OUTCOMES: tuple[Outcome, ...] = (HOLDS, FAILS, UNKNOWN)  # outcome codes 0, 1, 2 of the vectorised checks

# --------------------------------------------------------------------------- thresholds, with their reasons

PAPER_PROFILES = ("paper",)  # profiles that use the paper's settings; any other is marked as not
BOOTSTRAP_RESAMPLES = 1000  # resamples per verdict: a robustness of 97% is then known to about +-0.5%
BOOTSTRAP_SEED = 0  # fixed: the same data give the same robustness on every machine
MIN_EPISODES = 20  # fewer episodes per agent than this: returns say nothing yet
MIN_TRAIN_STEPS = 300  # fewer training steps before the first stop: no gradient trend to read
MIN_SOLVE_EPISODES = 300  # shorter runs are not expected to meet the 100-episode solve rule
LEARNED_GAP = 0.1  # "learned": final return above random play by 10% of the gap to the solve threshold
NO_BETTER_GAP = 0.1  # "no better than random": final return within 10% of that gap above random play
LEARNS_WELL_GAP = 0.5  # "learns (sub-)optimal policies": closes half of the gap to the solve threshold
SOLVED_SHARE = 0.5  # "solves the environment": at least half of the agents meet the solve rule
NOISE_SIGMAS = 2.0  # "by more than the agents' noise": a difference of means beyond 2 standard errors
MAJORITY = 0.5  # "most settings" and per-environment curve votes: strictly more than half
PEAK_DROP = 0.8  # a curve "rises then falls" when its start and end lie below 80% of its peak
START_SHARE = 20  # the start of a curve is the mean of its first 1/20th
PEAK_WINDOW = 2.0  # "peak around 10k steps": the peak lies within a factor 2 of the stated step
PEAK_SPAN = 1.5  # the peak location is judged only on series that reach 1.5x the stated step
SPEARMAN_MIN_POINTS = 3  # a rank correlation over fewer points says nothing
TREND_RHO = 0.8  # |Spearman rho| at or above this is a clear monotone trend (claim 10)
R2_MIN = 0.9  # an exponential fit with a lower R^2 does not describe "decays exponentially" (claim 8)
R2_MARGIN = 0.02  # the polynomial fit beats the exponential one clearly when its R^2 is this much higher
MIN_FIT_POINTS = 4  # exponential vs polynomial R^2 needs >= 2 residual degrees of freedom per line
SAME_ORDER_RATIO = 10.0  # "same order": max/min over n of the gradient level below one order of magnitude
# Barren-plateau decay rates per qubit of claim 8's global cost (McClean et al., Cerezo et al.): the
# gradient variance falls like 2^-n, its norm like 2^-n/2. "Same order" (claim 9) needs the fitted
# log-slope's confidence interval to lie within a quarter of these rates.
BP_RATE_VARIANCE = math.log(2.0)
BP_RATE_NORM = math.log(2.0) / 2
SAME_ORDER_RATE_SHARE = 0.25
CI_LEVEL = 0.95  # confidence level of fitted slopes
SKOLIK_12Q_ACCURACY = 0.70  # claim 10: Skolik validation accuracy stays below 70% at 12 qubits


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
class Verdict:
    """One row of a claims table: one part of one claim, on one environment (or data setting)."""

    claim: str  # claim number of docs/study.md#s9, e.g. "4"
    part: str  # the paper's statement of this part, short
    env: str  # environment or data setting it was judged on ("" when it spans all)
    outcome: Outcome
    headline: str  # the short number(s) behind the outcome, for the table cell
    details: dict = field(default_factory=dict)  # every number, machine-readable (claims.json)
    robustness: float | None = None  # share of bootstrap resamples of agents with the same outcome

    @property
    def label(self) -> str:
        """The outcome with its robustness, e.g. "holds (97%)"."""
        return self.outcome if self.robustness is None else f"{self.outcome} ({self.robustness:.0%})"

    def row(self) -> dict:
        """Table row: claim (number, statement, environment), numbers, verdict with robustness."""
        where = f" [{self.env}]" if self.env else ""
        return {"claim": f"{self.claim}. {self.part}{where}", "numbers": self.headline, "verdict": self.label}

    def record(self, profile: str | None = None) -> dict:
        """claims.json entry: the row plus the outcome, robustness, details and settings note."""
        return {**self.row(), "verdict": self.outcome, "verdict_label": self.label, "id": self.claim,
                "part": self.part, "env": self.env, "robustness": self.robustness, "details": self.details,
                "profile": profile, "paper_settings": paper_settings(profile), "settings": settings_note(profile)}


def unknown(claim: str, part: str, env: str, reason: str, **details) -> Verdict:
    """A "not enough data" row that names its reason (a part left out is never hidden)."""
    return Verdict(claim, part, env, UNKNOWN, reason, {"reason": reason, **details})


def codes(holds: np.ndarray, fails: np.ndarray | bool = False) -> np.ndarray:
    """Outcome codes per resample: 0 where ``holds``, else 1 where ``fails``, else 2 (not enough data)."""
    holds, fails = np.asarray(holds, dtype=bool), np.asarray(fails, dtype=bool)
    return np.where(holds, 0, np.where(fails, 1, 2))


def decide(claim: str, part: str, env: str, outcome_codes: np.ndarray, headline: str, details: dict) -> Verdict:
    """A Verdict from per-resample outcome codes (row 0 observed): outcome and robustness."""
    c = np.atleast_1d(np.asarray(outcome_codes))
    robustness = float(np.mean(c[1:] == c[0])) if len(c) > 1 else None
    return Verdict(claim, part, env, OUTCOMES[int(c[0])], headline, _plain(details), robustness)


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

    columns = ("claim", "numbers", "verdict")

    def __init__(self, verdicts: Sequence[Verdict], profile: str | None = None):
        import pandas as pd  # heavy: loaded only when a table is made (verdicts themselves need numpy only)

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
    of one verdict, so the statistics of one resample all come from the same agents.
    """

    def __init__(self, key: str, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED):
        self.resamples = resamples
        self._rng = np.random.default_rng([seed, zlib.crc32(key.encode())])
        self._cache: dict[int, np.ndarray] = {}

    def weights(self, run, n: int) -> np.ndarray:
        key = id(run)
        if key not in self._cache:
            counts = self._rng.multinomial(n, np.full(n, 1.0 / n), size=self.resamples) if n > 0 else None
            observed = np.full((1, n), 1.0 / max(n, 1))
            self._cache[key] = observed if counts is None else np.vstack([observed, counts / n])
        return self._cache[key]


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
    from scipy.stats import rankdata  # heavy: loaded only when a trend is tested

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
        from scipy.stats import t  # heavy: loaded only when a fit's interval is asked for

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
