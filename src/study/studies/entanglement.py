"""Entanglement in the UQC (paper Fig. 7): claim 7 of docs/study.md#s9, one row per part and environment."""
from __future__ import annotations

import numpy as np

from .. import plots
from .. import verdict as V
from ..verdict import Resampler, Verdict
from . import _rl
from ._panels import draw
from ._rl import config_label, env_of, envs, model

NAME = "entanglement"
PARAMS = "params/entanglement.yaml"
PANEL_TITLES = ("with entanglement", "no entanglement")
SINGLE_NOTE = "The single-qubit UQC (no CZ ring to switch) is drawn in both panels."


def _ring(r) -> tuple[str, ...]:
    """The panels of a run: with entanglement (left), without (right); the single qubit in both."""
    if model(r).family == "uqc_single":
        return PANEL_TITLES
    return PANEL_TITLES[:1] if model(r).entanglement else PANEL_TITLES[1:]


PANELS = {  # the paper's Fig. 7: with entanglement (left), without (right); its gradients are not in the paper
    "fig7_uqc_returns": lambda results: plots.plot_returns(results, window=10, split=_ring, skip=("entanglement",),
                                                           note=SINGLE_NOTE),
    "fig7_uqc_gradients": lambda results: plots.plot_gradients(
        results, split=_ring, skip=("entanglement",), metrics_down=True,
        note="Not a figure of the paper: the gradient norm (above) and its variance (below) of Fig. 7's runs. "
             + SINGLE_NOTE),
}
MULTI = ("uqc_full", "uqc_partial")
SOLVES_WITH_ONE_QUBIT = "CartPole-v0"  # the paper: "even a single-qubit UQC is capable of solving Cartpole-v0"
NEEDS_MORE_QUBITS = "Acrobot-v1"  # the paper: "Acrobot-v1 needs a VQC with higher width"


def panels(results, out, names=None):
    """Save Fig. 7 (returns) and its gradients, or only ``names``; returns the files written."""
    return draw(PANELS, results, out, names)


def claims(results, random_returns: dict | None = None) -> list[Verdict]:
    """Claim 7's four parts, per environment."""
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env]
        out += needs_entanglement(runs, env, random_returns)
        out.append(full_without_entanglement(runs, env, random_returns))
    out.append(single_qubit_solves([r for r in results if env_of(r) == SOLVES_WITH_ONE_QUBIT]))
    out.append(needs_more_qubits([r for r in results if env_of(r) == NEEDS_MORE_QUBITS], random_returns))
    return out


def needs_entanglement(runs, env: str, random_returns: dict | None = None) -> list[Verdict]:
    """Partial encoding without CZ does not learn (the package's ``learned`` rule) while with CZ it does,
    at every n; a pair where the CZ run did not learn either cannot tell and is its own row."""
    part = "Partial encoding needs entanglement"
    partial = [r for r in runs if model(r).family == "uqc_partial"]
    compared = _rl.pairs(partial, "entanglement", lambda r: model(r).n_qubits)
    if not _rl.enough_returns([r for p in compared for r in p]):
        reason = f"needs partial-encoding runs with and without CZ, {V.MIN_EPISODES}+ episodes"
        return [V.unknown("7", part, env, reason)]
    rs = Resampler(f"7:needs:{env}")
    on = np.stack([_rl.learned(a, rs, random_returns) for a, _ in compared])  # (P, B)
    off = np.stack([_rl.learned(b, rs, random_returns) for _, b in compared])
    fails = off.any(0)  # some partial run learned without entanglement: it does not need it
    holds = (on & ~off).all(0)
    finals = [(float(_rl.final_returns(a, rs)[0]), float(_rl.final_returns(b, rs)[0])) for a, b in compared]
    headline = "; ".join(f"n={model(a).n_qubits}: CZ {x:.1f} ({'learned' if on[i, 0] else 'not learned'}) vs "
                         f"no CZ {y:.1f} ({'learned' if off[i, 0] else 'not learned'})"
                         for i, ((a, _), (x, y)) in enumerate(zip(compared, finals)))
    details = {"qubits": [model(a).n_qubits for a, _ in compared], "final_cz": [x for x, _ in finals],
               "final_no_cz": [y for _, y in finals], "learn_goal": _rl.goal(env, V.LEARNED_GAP, random_returns)}
    return [V.decide("7", part, env, V.codes(holds, fails), headline, details)]


def full_without_entanglement(runs, env: str, random_returns: dict | None = None) -> Verdict:
    """Every full-encoding run without CZ closes LEARNS_WELL_GAP of the gap to the solve threshold.
    Judged where some UQC of the environment did: otherwise the runs are too short to tell."""
    part = "Full encoding learns without entanglement"
    full_off = [r for r in runs if model(r).family == "uqc_full" and not model(r).entanglement]
    uqc = [r for r in runs if model(r).family in MULTI]
    if not _rl.enough_returns(full_off):
        return V.unknown("7", part, env, f"no full-encoding run without CZ with {V.MIN_EPISODES}+ episodes")
    rs = Resampler(f"7:full:{env}")
    target = _rl.goal(env, V.LEARNS_WELL_GAP, random_returns)
    some = np.stack([_rl.final_returns(r, rs) >= target for r in uqc]).any(0)
    finals = np.stack([_rl.final_returns(r, rs) for r in full_off])
    ok = (finals >= target).all(0)
    headline = ", ".join(f"n={model(r).n_qubits}: {f:.1f}" for r, f in zip(full_off, finals[:, 0])) + \
        f" (goal {target:.1f})" + ("" if some[0] else "; no UQC reached the goal: too short to tell")
    details = {"runs": [config_label(r) for r in full_off], "final": finals[:, 0], "goal": target}
    return V.decide("7", part, env, V.codes(some & ok, some & ~ok), headline, details)


def single_qubit_solves(runs) -> Verdict:
    """At least SOLVED_SHARE of the single-qubit agents meet the solve rule (runs of MIN_SOLVE_EPISODES+)."""
    part, env = "A single-qubit UQC solves the environment", SOLVES_WITH_ONE_QUBIT
    single = [r for r in runs if model(r).family == "uqc_single"]
    if not single or _rl.episodes(single[0]) < V.MIN_SOLVE_EPISODES:
        return V.unknown("7", part, env, f"needs a single-qubit run of {V.MIN_SOLVE_EPISODES}+ episodes")
    frac = _rl.solved_fractions(single[0], Resampler(f"7:single:{env}"))
    ok = frac >= V.SOLVED_SHARE
    return V.decide("7", part, env, V.codes(ok, ~ok), f"{frac[0]:.0%} of agents solved", {"solved": frac[0]})


def needs_more_qubits(runs, random_returns: dict | None = None) -> Verdict:
    """Agent against agent, per multi-qubit UQC with CZ: its final return beats the single qubit's by more
    than NOISE_SIGMAS standard errors of the difference, in more than half of those runs (not the best
    of them), and the single qubit does not solve. Against: the single qubit solves, or scores at least
    as high as more than half of them. Otherwise (gaps within the noise) not enough data."""
    part, env = "The environment needs more than one qubit", NEEDS_MORE_QUBITS
    single = [r for r in runs if model(r).family == "uqc_single"]
    multi = [r for r in runs if model(r).family in MULTI and model(r).entanglement]
    if not single or not multi or not _rl.enough_returns(single + multi):
        return V.unknown("7", part, env, f"needs single- and multi-qubit runs with {V.MIN_EPISODES}+ episodes")
    rs = Resampler(f"7:more:{env}")
    one, one_se = _rl.agent_mean_and_se(single[0], rs, _per_agent_final(single[0]))
    each = [_rl.agent_mean_and_se(r, rs, _per_agent_final(r)) for r in multi]
    gaps = np.stack([m - one for m, _ in each])  # (R, B)
    noise = np.stack([np.hypot(se, one_se) for _, se in each])
    learned_any = np.stack([_rl.learned(r, rs, random_returns) for r in multi]).any(0)
    solved = _rl.solved_fractions(single[0], rs)
    holds = ((gaps > V.NOISE_SIGMAS * noise).mean(0) > V.MAJORITY) & (solved < V.SOLVED_SHARE) & learned_any
    fails = (learned_any & ((gaps <= 0).mean(0) > V.MAJORITY)) | (solved >= V.SOLVED_SHARE)
    clear = int((gaps[:, 0] > V.NOISE_SIGMAS * noise[:, 0]).sum())
    headline = (f"1 qubit {one[0]:.1f} +- {one_se[0]:.1f}; {clear}/{len(multi)} multi-qubit CZ runs higher by "
                f"more than {V.NOISE_SIGMAS:g} standard errors: " + ", ".join(f"{m[0]:.1f}" for m, _ in each))
    if not learned_any[0]:
        headline += "; no multi-qubit run learned: too short to tell"
    details = {"single": one[0], "single_se": one_se[0], "multi_runs": [config_label(r) for r in multi],
               "multi": [m[0] for m, _ in each], "multi_se": [se[0] for _, se in each], "single_solved": solved[0]}
    return V.decide("7", part, env, V.codes(holds, fails), headline, details)


def _per_agent_final(r, last: int = 100) -> np.ndarray:
    return np.nanmean(np.asarray(r.metrics["returns"], dtype=float)[:, -last:], axis=1)
