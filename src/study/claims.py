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


# --------------------------------------------------------------------------- RL helpers

MIN_EPISODES = 20  # fewer episodes per agent than this: returns say nothing
MIN_TRAIN_STEPS = 300  # fewer training steps before the first solve: no gradient trend to read
MIN_SOLVE_EPISODES = 300  # shorter runs are not expected to meet a 100-episode solve rule


def _env(r) -> str:
    return r.config.env


def _m(r):
    return r.config.model


def _enough_returns(results) -> bool:
    return bool(results) and all(r.metrics["returns"].shape[1] >= MIN_EPISODES for r in results)


def mean_return(r) -> float:
    """Mean over agents and over all episodes: the area under the learning curve."""
    import numpy as np

    return float(np.nanmean(r.metrics["returns"]))


def final_return(r, last: int = 100) -> float:
    """Mean over agents of the mean return over their last ``last`` episodes."""
    from .metrics import final_return as f

    return f(r.metrics["returns"], last)


_RANDOM: dict = {}


def random_policy_return(env_id: str, episodes: int = 50, seed: int = 0) -> float:
    """Mean return of a uniformly random policy on the real environment (cached)."""
    key = (env_id, episodes, seed)
    if key not in _RANDOM:
        import numpy as np

        from .envs import env_spec, make_env

        env, rng, total = make_env(env_id), np.random.default_rng(seed), 0.0
        env.reset(seed=seed)
        for _ in range(episodes):
            done = False
            while not done:
                _, r, term, trunc, _ = env.step(int(rng.integers(env_spec(env_id).actions)))
                total += r
                done = term or trunc
            env.reset()
        _RANDOM[key] = total / episodes
    return _RANDOM[key]


def describe(r) -> str:
    m = _m(r)
    bits = [m.family, f"n={m.n_qubits}"]
    if m.family.startswith("skolik"):
        bits += [f"in={'on' if m.input_scaling else 'off'}", f"out={'on' if m.output_scaling else 'off'}"]
    else:
        bits += [f"ent={'on' if m.entanglement else 'off'}"]
    return f"{_env(r)} " + " ".join(bits)


def _pairs(results, axis: str, key):
    """Pairs (with axis True, with axis False) of runs equal in everything that key(r) returns."""
    on, off = {}, {}
    for r in results:
        (on if getattr(_m(r), axis) else off)[key(r)] = r
    return [(on[k], off[k]) for k in on if k in off]


# --------------------------------------------------------------------------- claims 1-3, 5 (Fig. 4, 5)


def claim_no_output_scaling(results, random_returns: dict | None = None) -> Verdict:
    """S9.1: without trainable output scaling the returns are no better than a random policy."""
    from .envs import env_spec

    claim = "No output scaling -> returns no better than a random policy"
    runs = [r for r in results if not _m(r).output_scaling]
    if not _enough_returns(runs):
        return Verdict(claim, UNKNOWN, "no runs without output scaling, or too few episodes")
    rows, ok = [], True
    for r in runs:
        base = _random(r, random_returns)
        # "No better": within 10% of the gap between random play and the solve threshold.
        margin = 0.1 * abs(env_spec(_env(r)).solve_threshold - base)
        value = final_return(r)
        ok &= value <= base + margin
        rows.append(f"{describe(r)}: {value:.1f} (random {base:.1f})")
    return Verdict(claim, HOLDS if ok else FAILS, "; ".join(rows))


def _random(r, random_returns: dict | None) -> float:
    base = (random_returns or {}).get(_env(r))
    return random_policy_return(_env(r)) if base is None else base


def learned(r, random_returns: dict | None = None) -> bool:
    """Final return above random play by at least 10% of the gap to the solve threshold."""
    from .envs import env_spec

    base = _random(r, random_returns)
    return final_return(r) >= base + 0.1 * (env_spec(_env(r)).solve_threshold - base)


def _better_in(pairs, fraction: float, claim: str, what: str, random_returns: dict | None = None) -> Verdict:
    """Is the first run of each pair better (mean return over all episodes)?

    Pairs where neither run learned anything say nothing about which setting is better and are left
    out; with none left the verdict is "not enough data".
    """
    if not pairs or not _enough_returns([r for p in pairs for r in p]):
        return Verdict(claim, UNKNOWN, f"no comparable pairs {what}, or too few episodes")
    informative = [(a, b) for a, b in pairs if learned(a, random_returns) or learned(b, random_returns)]
    skipped = len(pairs) - len(informative)
    note = f" ({skipped} pairs left out: neither run beat random play)" if skipped else ""
    if not informative:
        return Verdict(claim, UNKNOWN, f"in no pair {what} did either run learn beyond random play")
    wins = [mean_return(a) > mean_return(b) for a, b in informative]
    rows = [f"{describe(a)}: {mean_return(a):.1f} vs {mean_return(b):.1f}" for a, b in informative]
    ok = sum(wins) >= fraction * len(wins) if fraction < 1 else all(wins)
    evidence = f"{sum(wins)}/{len(wins)} pairs higher (mean return over all episodes){note}: " + "; ".join(rows)
    return Verdict(claim, HOLDS if ok else FAILS, evidence, {"wins": sum(wins), "pairs": len(wins)})


def claim_input_scaling(results, random_returns: dict | None = None) -> Verdict:
    """S9.2: trainable input scaling gives higher returns, other settings equal (output scaling on)."""
    runs = [r for r in results if _m(r).output_scaling]
    pairs = _pairs(runs, "input_scaling", lambda r: (_env(r), _m(r).family))
    return _better_in(pairs, 1.0, "Input scaling -> higher returns than without", "with output scaling on", random_returns)


def claim_reuploading(results, random_returns: dict | None = None) -> Verdict:
    """S9.3: data re-uploading gives higher returns in most settings."""
    key = lambda r: (_env(r), _m(r).input_scaling, _m(r).output_scaling)  # noqa: E731
    base = {key(r): r for r in results if _m(r).family == "skolik_baseline"}
    pairs = [(r, base[key(r)]) for r in results if _m(r).family == "skolik_reuploading" and key(r) in base]
    return _better_in(pairs, 0.5 + 1e-9, "Data re-uploading -> higher returns in most settings", "baseline vs re-uploading",
                      random_returns)


def _grad_curves(r):
    from .metrics import gradient_stats

    return gradient_stats(r.metrics["grad_norm_total"])


def claim_gradient_trend(results) -> Verdict:
    """S9.4: CartPole gradient norm and variance rise, peak, then fall; Acrobot they keep rising."""
    claim = "CartPole: gradient norm/variance rise, peak, then fall; Acrobot: they keep rising"
    runs = [r for r in results if _m(r).output_scaling]
    rows, votes = [], []
    for r in runs:
        mean, var = _grad_curves(r)
        if len(mean) < MIN_TRAIN_STEPS:
            continue
        for name, curve in (("norm", mean), ("var", var)):
            peak = int(curve.argmax())
            hi, start, end = curve[peak], curve[: max(1, len(curve) // 20)].mean(), curve[-1]
            if _env(r) == "CartPole-v0":
                ok = start < 0.8 * hi and end < 0.8 * hi and 0 < peak < len(curve) - 1
            else:
                ok = end >= 0.8 * hi and end > start
            votes.append(ok)
            rows.append(f"{describe(r)} {name}: start {start:.3g}, peak {hi:.3g} at step {peak}, end {end:.3g}")
    if not votes:
        return Verdict(claim, UNKNOWN, f"fewer than {MIN_TRAIN_STEPS} training steps before the first solve")
    ok = sum(votes) > len(votes) / 2
    return Verdict(claim, HOLDS if ok else FAILS, f"{sum(votes)}/{len(votes)} curves follow the pattern: " + "; ".join(rows))


def claim_reuploading_variance(results) -> Verdict:
    """S9.5: re-uploading models reach the largest gradient variance (per environment)."""
    import numpy as np

    claim = "Re-uploading models have the largest gradient variance"
    rows, ok, seen = [], True, False
    for env in sorted({_env(r) for r in results}):
        peaks = []  # (peak variance, run)
        for r in results:
            if _env(r) != env:
                continue
            _, var = _grad_curves(r)
            if len(var) >= MIN_TRAIN_STEPS:
                peaks.append((float(np.nanmax(var)), r))
        if len({_m(r).family for _, r in peaks}) < 2:
            continue
        seen = True
        value, best = max(peaks, key=lambda p: p[0])
        ok &= _m(best).family == "skolik_reuploading"
        rows.append(f"{env}: largest peak variance {value:.3g} from {describe(best)}")
    if not seen:
        return Verdict(claim, UNKNOWN, "need both families with enough training steps")
    return Verdict(claim, HOLDS if ok else FAILS, "; ".join(rows))


# --------------------------------------------------------------------------- claim 6 (Fig. 6, 7)


def _spearman(x, y) -> float:
    import numpy as np

    rx, ry = np.argsort(np.argsort(x)), np.argsort(np.argsort(y))
    if np.std(rx) == 0 or np.std(ry) == 0:
        return 0.0
    return float(np.corrcoef(rx, ry)[0, 1])


def claims_target_period(results, random_returns: dict | None = None) -> list[Verdict]:
    """S9.6: larger C converges more slowly; C=1 as good as moderate C; the loss is calmer as C grows.

    The two return claims read only environments where at least one C learned beyond random play.
    """
    import numpy as np

    from .metrics import rolling_mean

    texts = (
        "Larger C -> slower convergence",
        "C = 1 as good as or better than moderate C",
        "Loss more stable (lower peaks) as C grows",
    )
    verdicts = []
    for text, test in zip(texts, ("speed", "small", "loss")):
        rows, votes = [], []
        for env in sorted({_env(r) for r in results}):
            runs = sorted((r for r in results if _env(r) == env), key=lambda r: r.config.dqn.target_every)
            if len(runs) < 3 or not _enough_returns(runs):
                continue
            cs = [r.config.dqn.target_every for r in runs]
            auc = [mean_return(r) for r in runs]
            if test != "loss" and not any(learned(r, random_returns) for r in runs):
                rows.append(f"{env}: no C learned beyond random play, left out")
                continue
            if test == "speed":
                rho = _spearman(cs, auc)
                votes.append(rho < 0)
                rows.append(f"{env}: Spearman(C, mean return) = {rho:.2f}; " + ", ".join(f"C={c}: {a:.1f}" for c, a in zip(cs, auc)))
            elif test == "small":
                # Noise allowance: one standard error of the C=1 mean over agents.
                per_agent = np.nanmean(runs[0].metrics["returns"], axis=1)
                se = float(np.std(per_agent) / np.sqrt(len(per_agent)))
                votes.append(auc[0] + se >= auc[1])
                rows.append(f"{env}: C={cs[0]}: {auc[0]:.1f} +- {se:.1f} vs C={cs[1]}: {auc[1]:.1f}")
            else:
                peaks = [float(np.nanmax(rolling_mean(np.nanmean(r.metrics["loss"], axis=0), 100))) for r in runs]
                rho = _spearman(cs, peaks)
                votes.append(rho < 0)
                rows.append(f"{env}: Spearman(C, loss peak) = {rho:.2f}; " + ", ".join(f"C={c}: {p:.3g}" for c, p in zip(cs, peaks)))
        if not votes:
            verdicts.append(Verdict(text, UNKNOWN, "; ".join(rows) or "need at least 3 values of C with enough episodes"))
        else:
            verdicts.append(Verdict(text, HOLDS if all(votes) else FAILS, "; ".join(rows)))
    return verdicts


# --------------------------------------------------------------------------- claim 7 (Fig. 8)


def claims_entanglement(results, random_returns: dict | None = None) -> list[Verdict]:
    """S9.7: partial encoding needs entanglement; full learns without; 1 qubit solves CartPole, not Acrobot."""
    from .envs import env_spec
    from .metrics import solved_fraction

    out = []
    uqc = [r for r in results if _m(r).family in ("uqc_full", "uqc_partial")]
    key = lambda r: (_env(r), _m(r).family, _m(r).n_qubits)  # noqa: E731
    partial = [p for p in _pairs(uqc, "entanglement", key) if _m(p[0]).family == "uqc_partial"]
    out.append(_better_in(partial, 1.0, "Partial encoding needs entanglement", "partial encoding, CZ on vs off", random_returns))

    claim = "Full encoding learns without entanglement"
    full_off = [r for r in uqc if _m(r).family == "uqc_full" and not _m(r).entanglement]
    # Judged only where some UQC of the same environment learned: else the run is too short to tell.
    full_off = [r for r in full_off if any(learned(u, random_returns) for u in uqc if _env(u) == _env(r))]
    if not _enough_returns(full_off):
        out.append(Verdict(claim, UNKNOWN, "no full-encoding run without entanglement in an environment where some UQC learned"))
    else:
        rows, ok = [], True
        for r in full_off:
            base = _random(r, random_returns)
            # "Learns": closes at least half of the gap between random play and the solve threshold.
            goal = base + 0.5 * (env_spec(_env(r)).solve_threshold - base)
            ok &= final_return(r) >= goal
            rows.append(f"{describe(r)}: final {final_return(r):.1f} (random {base:.1f}, half-way {goal:.1f})")
        out.append(Verdict(claim, HOLDS if ok else FAILS, "; ".join(rows)))

    single = [r for r in results if _m(r).family == "uqc_single"]
    cart = [r for r in single if _env(r) == "CartPole-v0"]
    claim = "A single-qubit UQC solves CartPole-v0"
    if not cart or cart[0].metrics["returns"].shape[1] < MIN_SOLVE_EPISODES:
        out.append(Verdict(claim, UNKNOWN, f"needs a CartPole single-qubit run of at least {MIN_SOLVE_EPISODES} episodes"))
    else:
        frac = solved_fraction(cart[0].metrics["solved_episode"])
        out.append(Verdict(claim, HOLDS if frac >= 0.5 else FAILS, f"{frac:.0%} of agents solved", {"solved": frac}))

    claim = "Acrobot-v1 needs more than one qubit"
    acro1 = [r for r in single if _env(r) == "Acrobot-v1"]
    multi = [r for r in uqc if _env(r) == "Acrobot-v1"]
    if not acro1 or not multi or not _enough_returns(acro1 + multi):
        out.append(Verdict(claim, UNKNOWN, "needs single- and multi-qubit Acrobot runs with enough episodes"))
    else:
        one = final_return(acro1[0])
        best = max(multi, key=final_return)
        evidence = f"1 qubit: final {one:.1f}; best multi-qubit {describe(best)}: {final_return(best):.1f}"
        if not learned(best, random_returns):
            out.append(Verdict(claim, UNKNOWN, evidence + " (no multi-qubit run learned: too short to tell)"))
        else:
            ok = final_return(best) > one and solved_fraction(acro1[0].metrics["solved_episode"]) < 0.5
            out.append(Verdict(claim, HOLDS if ok else FAILS, evidence))
    return out


# --------------------------------------------------------------------------- claim 9 (Fig. 10)


def claim_qubit_scaling(results, max_ratio: float = 10.0) -> Verdict:
    """S9.9: gradient norm and variance stay of the same order (ratio < max_ratio) as n grows."""
    import numpy as np

    claim = "Qubit scaling: gradient norm and variance stay of the same order as n grows"
    rows, ok, seen = [], True, False
    for env in sorted({_env(r) for r in results}):
        level = {}
        for r in results:
            if _env(r) != env:
                continue
            mean, var = _grad_curves(r)
            if len(mean) >= MIN_TRAIN_STEPS:
                level[_m(r).n_qubits] = (float(np.nanmedian(mean)), float(np.nanmedian(var)))
        if len(level) < 3:
            continue
        seen = True
        ns = sorted(level)
        for i, name in enumerate(("norm", "variance")):
            vals = np.array([level[n][i] for n in ns])
            ratio = float(vals.max() / max(vals.min(), 1e-300))
            ok &= ratio < max_ratio
            rows.append(f"{env} {name}: max/min over n={ns} is {ratio:.2f}")
    if not seen:
        return Verdict(claim, UNKNOWN, f"need at least 3 qubit counts with {MIN_TRAIN_STEPS}+ training steps")
    return Verdict(claim, HOLDS if ok else FAILS, "; ".join(rows))
