"""Entanglement in the UQC (paper Fig. 7): claim 7 of docs/study.md#s9, one row per part and environment."""
from __future__ import annotations

import numpy as np

from ..figures import plots
from ..judging import verdict as V
from ..judging.verdict import Resampler, Verdict
from . import _rl
from ._panels import Caption, draw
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


WHERE = "Sec. 4.6, Fig. 7"
NEEDS = V.Part("7", "Partial encoding needs entanglement", "models that use partial encoding require entanglement "
               "[...] When no entanglement is used, all the features of the state must be encoded into all qubits, "
               "otherwise the agent's lack the necessary information to achieve (near) optimal policies",
               WHERE + "; Table 1", ("NOISE_Z", "LEARNED_GAP"))
FULL = V.Part("7", "Full encoding learns without entanglement", "while models with full encoding are capable of "
              "learning (sub-)optimal policies", WHERE, ("LEARNED_GAP", "NOISE_Z"))
SINGLE = V.Part("7", "A single-qubit UQC solves the environment", "even a single-qubit UQC is capable of solving "
                "the Cartpole-v0 environment", WHERE, ("SOLVED_SHARE", "NOISE_Z"))
MORE = V.Part("7", "The environment needs more than one qubit", "but the Acrobot-v1 environment needs a VQC with "
              "higher width to learn a decent policy", WHERE, ("LEARNED_GAP", "NOISE_Z", "MAJORITY"))


def claims(results, random_returns: dict | None = None) -> list[Verdict]:
    """Claim 7's four parts, per environment, each row with its threshold sensitivity."""
    return V.with_sensitivity(lambda: _claims(results, random_returns))


def _claims(results, random_returns: dict | None) -> list[Verdict]:
    out = []
    for env in envs(results):
        runs = [r for r in results if env_of(r) == env]
        out += needs_entanglement(runs, env, random_returns)
        out.append(full_without_entanglement(runs, env, random_returns))
    out.append(single_qubit_solves([r for r in results if env_of(r) == SOLVES_WITH_ONE_QUBIT]))
    out.append(needs_more_qubits([r for r in results if env_of(r) == NEEDS_MORE_QUBITS], random_returns))
    return out


def _state(code: int) -> str:
    return {1: "learned", -1: "not learned", 0: "within the noise of the line"}[int(code)]


def needs_entanglement(runs, env: str, random_returns: dict | None = None) -> list[Verdict]:
    """The sentence compares two models and states one level: at every n the partial-encoding run with CZ has a
    higher final return than the one without beyond the noise of the difference (the contrast), and the one
    without CZ does not reach a (near) optimal policy: it stays below the learned line beyond the noise (the
    level the sentence states of it; the CZ run's level is not stated). Against: at some n the run without CZ
    learned, or is ahead beyond the noise. Otherwise not enough data."""
    partial = [r for r in runs if model(r).family == "uqc_partial"]
    compared = _rl.pairs(partial, "entanglement", lambda r: model(r).n_qubits)
    if not _rl.enough_returns([r for p in compared for r in p]):
        return [NEEDS.unknown(env, f"needs partial-encoding runs with and without CZ, {V.MIN_EPISODES}+ episodes")]
    rs = Resampler(f"7:needs:{env}")
    final = lambda r: _rl.agent_mean_and_se(r, rs, _rl.per_agent_final(r))  # noqa: E731
    stats = [(final(a), final(b)) for a, b in compared]
    diffs = np.stack([x - y for (x, _), (y, _) in stats])  # (P, B)
    ses = np.stack([np.hypot(sx, sy) for (_, sx), (_, sy) in stats])
    side = V.beyond(diffs, ses)
    off = np.stack([_rl.learned(b, rs, random_returns) for _, b in compared])  # (P, B)
    holds, fails = ((side > 0) & (off < 0)).all(0), ((side < 0) | (off > 0)).any(0)
    z0 = diffs[:, 0] / ses[:, 0]
    headline = "; ".join(f"n={model(a).n_qubits}: CZ {x[0]:.1f} vs no CZ {y[0]:.1f} ({_state(o)}), difference "
                         f"{d:+.1f} (z {z:+.2f})"
                         for (a, _), ((x, _), (y, _)), d, z, o in zip(compared, stats, diffs[:, 0], z0, off[:, 0]))
    headline += f"; learned line {_rl.goal(env, V.th().LEARNED_GAP, random_returns):.1f}"
    powers = [V.power(d, se, len(_rl.per_agent_final(a))) for (a, _), d, se in zip(compared, diffs[:, 0], ses[:, 0])]
    details = {"qubits": [model(a).n_qubits for a, _ in compared], "final_cz": [x[0] for (x, _), _ in stats],
               "final_no_cz": [y[0] for _, (y, _) in stats], "difference": diffs[:, 0], "stderr": ses[:, 0],
               "no_cz_learned": off[:, 0], "learned_line": _rl.goal(env, V.th().LEARNED_GAP, random_returns)}
    return [NEEDS.decide(env, V.codes(holds, fails), headline, details, power=V.weakest(powers))]


def full_without_entanglement(runs, env: str, random_returns: dict | None = None) -> Verdict:
    """Every full-encoding run without CZ learned (the learned line under the noise rule); against: one
    stayed below it beyond the noise. Judged where some UQC of the environment learned: otherwise the
    runs are too short to tell."""
    full_off = [r for r in runs if model(r).family == "uqc_full" and not model(r).entanglement]
    uqc = [r for r in runs if model(r).family in MULTI]
    if not _rl.enough_returns(full_off):
        return FULL.unknown(env, f"no full-encoding run without CZ with {V.MIN_EPISODES}+ episodes")
    rs = Resampler(f"7:full:{env}")
    line = _rl.goal(env, V.th().LEARNED_GAP, random_returns)
    some = (np.stack([_rl.learned(r, rs, random_returns) for r in uqc]) > 0).any(0)
    side = np.stack([_rl.learned(r, rs, random_returns) for r in full_off])
    stats = [_rl.agent_mean_and_se(r, rs, _rl.per_agent_final(r)) for r in full_off]
    headline = ", ".join(f"n={model(r).n_qubits}: {m[0]:.1f} +- {se[0]:.1f} ({_state(c)})"
                         for r, (m, se), c in zip(full_off, stats, side[:, 0])) + f" (learned line {line:.1f})"
    headline += "" if some[0] else "; no UQC learned: too short to tell"
    details = {"runs": [config_label(r) for r in full_off], "final": [m[0] for m, _ in stats],
               "stderr": [se[0] for _, se in stats], "learned_line": line}
    power = V.weakest([V.power(m[0] - line, se[0], len(_rl.per_agent_final(r))) for r, (m, se) in zip(full_off, stats)])
    return FULL.decide(env, V.codes(some & (side > 0).all(0), some & (side < 0).any(0)), headline, details, power=power)


def single_qubit_solves(runs) -> Verdict:
    """The share of single-qubit agents that meet the solve rule lies above SOLVED_SHARE beyond its binomial
    noise (runs of MIN_SOLVE_EPISODES+); against: below it beyond the noise."""
    env = SOLVES_WITH_ONE_QUBIT
    single = [r for r in runs if model(r).family == "uqc_single"]
    if not single or _rl.episodes(single[0]) < V.MIN_SOLVE_EPISODES:
        return SINGLE.unknown(env, f"needs a single-qubit run of {V.MIN_SOLVE_EPISODES}+ episodes")
    frac = _rl.solved_fractions(single[0], Resampler(f"7:single:{env}"))
    n = len(single[0].metrics["solved_episode"])
    se = np.sqrt(frac * (1 - frac) / n)
    side = V.beyond(frac, se, V.th().SOLVED_SHARE)
    return SINGLE.decide(env, V.codes(side > 0, side < 0), f"{frac[0]:.0%} of {n} agents solved (line "
                         f"{V.th().SOLVED_SHARE:.0%})", {"solved": frac[0], "stderr": se[0], "agents": n},
                         power=V.power(frac[0] - V.th().SOLVED_SHARE, se[0], n, "agents"))


def needs_more_qubits(runs, random_returns: dict | None = None) -> Verdict:
    """The single qubit stays below the learned line beyond the noise, and more than MAJORITY of the
    multi-qubit UQC runs with CZ beat its final return beyond the noise of the difference. Against: the
    single qubit learned, or at least 1 - MAJORITY of those runs trail it beyond the noise."""
    env = NEEDS_MORE_QUBITS
    single = [r for r in runs if model(r).family == "uqc_single"]
    multi = [r for r in runs if model(r).family in MULTI and model(r).entanglement]
    if not single or not multi or not _rl.enough_returns(single + multi):
        return MORE.unknown(env, f"needs single- and multi-qubit runs with {V.MIN_EPISODES}+ episodes")
    rs = Resampler(f"7:more:{env}")
    one, one_se = _rl.agent_mean_and_se(single[0], rs, _rl.per_agent_final(single[0]))
    each = [_rl.agent_mean_and_se(r, rs, _rl.per_agent_final(r)) for r in multi]
    side = np.stack([V.beyond(m - one, np.hypot(se, one_se)) for m, se in each])  # (R, B)
    alone = _rl.learned(single[0], rs, random_returns)
    holds = (alone < 0) & ((side > 0).mean(0) > V.th().MAJORITY)
    fails = (alone > 0) | ((side < 0).mean(0) >= 1 - V.th().MAJORITY)
    headline = (f"1 qubit {one[0]:.1f} +- {one_se[0]:.1f} ({_state(alone[0])}); {int((side[:, 0] > 0).sum())}/"
                f"{len(multi)} multi-qubit CZ runs higher beyond the noise: "
                + ", ".join(f"{m[0]:.1f}" for m, _ in each))
    details = {"single": one[0], "single_se": one_se[0], "multi_runs": [config_label(r) for r in multi],
               "multi": [m[0] for m, _ in each], "multi_se": [se[0] for _, se in each]}
    n = len(_rl.per_agent_final(single[0]))
    power = V.weakest([V.power(m[0] - one[0], float(np.hypot(se[0], one_se[0])), n) for m, se in each])
    return MORE.decide(env, V.codes(holds, fails), headline, details, power=power)


# --------------------------------------------------------------------------- the notebook's text

CIRCUITS_HEADING = "The circuits: UQC with 1, 2 and 4 qubits, full and partial encoding, CZ ring on and off"
CAPTIONS = (  # the notebook's figure sections, shown by study.notebook.show: the paper's words by its panels
    Caption("Fig. 7: returns", ("fig7_uqc_returns",),
            shows="""
            The mean return of UQC models with a CZ ring between layers (entanglement) and without it, for one qubit
            and for 2 and 4 qubits with full encoding (every qubit sees every feature) or partial encoding (each
            qubit sees its own share of the features), on CartPole-v0 and Acrobot-v1: with entanglement on the left,
            without on the right, the single-qubit UQC (no CZ ring to switch) in both.
            """,
            look="""
            Without entanglement, full encoding still learns (sub-)optimal policies but partial encoding does not:
            its qubits then lack the other features. A single-qubit UQC can solve CartPole-v0, while Acrobot-v1
            needs more qubits to learn a decent policy. Line style tells the encodings apart, colour the number of
            qubits; the footer names the profile, the number of agents and what the shading is.
            """),
    Caption("Gradients (not in the paper's Fig. 7, shown for completeness)", ("fig7_uqc_gradients",), level=3),
)
CLAIMS_HEADING = "Claim 7, checked on this run"
