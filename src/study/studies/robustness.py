"""Robustness (docs/study.md#s11): the paper's verdicts again under another choice, beside the reference's.

Each variant of ``params/robustness.yaml`` reruns one paper study with one change (a second seed, a choice the
paper leaves open) on the runs it selects; the sweep tags every run ``pair`` (the variant) and ``choice``
(``reference`` or ``alternative``). Every claim row the base study gives on those runs is judged twice, on the
reference's runs and on the alternative's, and the row says whether the two verdicts agree.
"""
from __future__ import annotations

import functools
from dataclasses import replace

from .. import plots
from .. import verdict as V
from ..paths import params_file
from ..sweep import variants
from ..verdict import Verdict
from . import entanglement, qubit_scaling, scaling_ablation, target_period
from ._panels import Caption, draw

NAME = "robustness"
PARAMS = "params/robustness.yaml"
BASES = {m.NAME: m for m in (scaling_ablation, target_period, entanglement, qubit_scaling)}  # the RL studies


def _pairs(results) -> dict[str, dict[str, list]]:
    """variant -> {"reference": runs, "alternative": runs}, in sweep order, for the variants with runs of both
    (a report drawn before an alternative ran has nothing to set beside the reference)."""
    out: dict[str, dict[str, list]] = {}
    for r in results:
        out.setdefault(r.tags["pair"], {"reference": [], "alternative": []})[r.tags["choice"]].append(r)
    return {name: runs for name, runs in out.items() if runs["reference"] and runs["alternative"]}


@functools.lru_cache(maxsize=1)
def _variants() -> dict[str, dict]:
    """The variants of params/robustness.yaml, read once (every row and figure asks)."""
    return variants(params_file(NAME))


def _about(name: str) -> dict:
    return _variants().get(name, {"study": "", "about": name})


def _figure(name: str):
    """Returns of the reference's runs (solid) and the alternative's (dashed) per environment."""
    def plot(results):
        runs = _pairs(results).get(name, {"reference": [], "alternative": []})
        return plots.plot_runs(runs["reference"] + runs["alternative"], ("returns",), skip=("pair",), window=10,
                               envs_across=True, note=f"{name}: {_about(name)['about']}; choice: reference or "
                                                      "alternative")
    return plot


VARIANT_OF = {f"robust_{name}_returns": name for name in ("seed_1", "truncation")}  # panel -> its variant
PANELS = {panel: _figure(name) for panel, name in VARIANT_OF.items()}


def panels(results, out, names=None):
    """Save one returns figure per variant present (of ``names``, default all); returns the files written."""
    present = _pairs(results)
    names = [n for n in names or PANELS if n not in PANELS or VARIANT_OF[n] in present]
    return draw(PANELS, results, out, names) if names else []


def claims(results) -> list[Verdict]:
    """Per variant, every row its base study gives, judged on the alternative's runs, with the reference's
    verdict on the reference's runs beside it (``details``: reference, agreement)."""
    out = []
    for name, runs in _pairs(results).items():
        base = BASES[_about(name)["study"]]
        reference = {_row_key(v): v for v in base.claims(runs["reference"])}
        for v in base.claims(runs["alternative"]):
            out.append(_against(v, reference.get(_row_key(v)), name))
    return out


def _row_key(v: Verdict) -> tuple[str, str, str]:
    return v.claim, v.part, v.env


def _against(alt: Verdict, ref: Verdict | None, name: str) -> Verdict:
    """The alternative's verdict on one row, with the reference's beside it and whether they agree."""
    ref_outcome = ref.outcome if ref is not None else V.UNKNOWN
    if alt.outcome == ref_outcome:
        agreement = "undecided" if alt.outcome == V.UNKNOWN else "agrees"
    else:
        agreement = "differs"
    headline = f"{name}: {agreement} (reference: {ref_outcome}); {alt.headline}"
    details = {"reference": ref_outcome, "agreement": agreement, "about": _about(name)["about"],
               "alternative": alt.details, "reference_details": ref.details if ref is not None else {}}
    return replace(alt, headline=headline, details=details, choice=name)


# --------------------------------------------------------------------------- the notebook's text

CIRCUITS_HEADING = "The circuits of the rerun studies"
CAPTIONS = (
    Caption("A second seed: target_period (Fig. 5) with seed 1", ("robust_seed_1_returns",),
            look="""
            The same four target periods C per environment, trained from master seed 1 (dashed) beside the
            reference's seed 0 (solid): every agent draws its environment, actions and initial parameters anew.
            Claim 6 survives the seed where the ordering of the curves in C stays the same.
            """),
    Caption("Time-limit truncation bootstrapped: scaling_ablation (Fig. 3), CartPole-v0",
            ("robust_truncation_returns",),
            look="""
            The four CartPole models with trainable output scaling (the ones that learn, so the only ones that reach
            the 200-step limit), with the time limit as a terminal transition, as the authors' gym had it (solid),
            and bootstrapped through it, as modern DQN does (dashed). The claims that compare these models (input
            scaling, data re-uploading, gradient shapes) should not depend on the choice.
            """),
)
CLAIMS_HEADING = "Claims under each alternative, beside the reference's verdict"
