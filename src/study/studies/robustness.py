"""Robustness (docs/study.md#s11): the paper's verdicts again under another choice, beside the reference's.

Each variant of ``params/robustness.yaml`` reruns one paper study with one change (a second seed, a choice the
paper leaves open) on the runs it selects; the sweep tags every run ``pair`` (the variant) and ``choice``
(``reference`` or ``alternative``). Every claim row the base study gives on those runs is judged twice, on the
reference's runs and on the alternative's, and the row says whether the two verdicts agree.
"""
from __future__ import annotations

import functools
from dataclasses import replace

from ..base.paths import params_file
from ..figures import plots
from ..judging import verdict as V
from ..judging.verdict import Verdict
from ..pipeline.variants import variants
from ..records.metrics import pool_agents
from ..records.results import Result
from . import barren_plateau, entanglement, qubit_scaling, scaling_ablation, supervised, target_period
from ._panels import Caption, draw

NAME = "robustness"
PARAMS = "params/robustness.yaml"
BASES = {m.NAME: m for m in (scaling_ablation, target_period, entanglement, qubit_scaling, barren_plateau,
                             supervised)}
POOLED = "pooled"  # the choice suffix of rows judged on the reference's and the rerun's agents together
MAX_LOOKS = 2  # pooled looks (a second seed, more agents) a row may get: looking until a test passes inflates it


def _pairs(results) -> dict[str, dict[str, list]]:
    """variant -> {"reference": runs, "alternative": runs, "missing": runs}, in sweep order, for the variants with
    runs of both: the reference's runs that the alternative's present reruns (a partial rerun is judged on what
    it has), and the reference's runs it does not rerun yet."""
    out: dict[str, dict[str, list]] = {}
    for r in results:
        out.setdefault(r.tags["pair"], {"reference": [], "alternative": []})[r.tags["choice"]].append(r)
    pairs = {}
    for name, runs in out.items():
        same = functools.partial(_same_run, name=name)
        rerun = {same(a): a.key for a in runs["alternative"]}
        reference = [r for r in runs["reference"] if same(r) in rerun]  # like with like while reruns are missing
        if any(rerun[same(r)] != r.key for r in reference):  # not only runs the variant leaves as they are
            pairs[name] = {"reference": reference, "alternative": runs["alternative"],
                           "missing": [r for r in runs["reference"] if same(r) not in rerun]}
    return pairs


@functools.lru_cache(maxsize=1)
def _variants() -> dict[str, dict]:
    """The variants of params/robustness.yaml, read once (every row and figure asks)."""
    return variants(params_file(NAME))


def _about(name: str) -> dict:
    return _variants().get(name, {"study": "", "about": name})


def _same_run(r, name: str = "") -> tuple:
    """What a reference run and its rerun share: the group and the study's own tags, less the tag of an axis the
    variant ``name`` sets for every run (data_seed_1 replaces supervised's data_seed axis by one value)."""
    replaced = {key.split(".")[-1] for key in (_about(name).get("set") or {})} if name else set()
    return r.group, tuple((k, v) for k, v in r.tags.items() if k not in ("pair", "choice", *replaced))


def pooled(runs: dict[str, list]) -> list[Result]:
    """Each reference run with its rerun's agents added (a second seed, more agents): one larger sample of
    independent agents, judged as the study judges any run (docs/study.md#s11)."""
    name = next((r.tags["pair"] for r in runs["reference"]), "")
    rerun = {_same_run(a, name): a for a in runs["alternative"]}
    out = []
    for r in runs["reference"]:
        a = rerun.get(_same_run(r, name))
        if a is None:
            continue
        config = replace(r.config, agents=r.config.agents + a.config.agents)
        spec = replace(r.spec, tags={**r.tags, "choice": POOLED}, config=config)
        out.append(Result(r.kind, f"{r.key}+{a.key}", r.path, config, r.meta,
                          lambda r=r, a=a: pool_agents([r.metrics, a.metrics]), spec=spec))
    return out


def _returns(name: str):
    """Returns of the reference's runs (solid) and the alternative's (dashed) per environment; a rerun the
    variant leaves unchanged (observables at n = 2, 4) is the reference's own run, drawn once."""
    def plot(results):
        runs = _pairs(results).get(name, {"reference": [], "alternative": []})
        own = {r.key for r in runs["reference"]}
        changed = [a for a in runs["alternative"] if a.key not in own]
        return plots.plot_runs(runs["reference"] + changed, ("returns",), skip=("pair",), window=10,
                               envs_across=True, label=_choice_label(name),
                               note=f"{name}: {_about(name)['about']}; solid: the reference's runs, dashed: "
                                    f"the rerun's ({name})")
    return plot


def _who(choice: str, name: str) -> str:
    """``reference``, or the variant's name for its rerun (``data_seed_1``): what a legend calls a choice."""
    return "reference" if choice == "reference" else name


def _choice_label(name: str):
    """A legend label that says which run it is: ``Skolik re-uploading, output scaling; agents_46, 36 agents``
    (the reference's runs: ``; reference, 10 agents``), not the tag's ``choice = alternative``."""
    def label(r) -> str:
        return f"{plots.describe(r, ('pair', 'choice'))}; {_who(r.tags.get('choice'), name)}, {r.config.agents} agents"
    return label


def _accuracy(name: str):
    """Final validation accuracy per n of both families, the reference's data (solid) and the variant's (dashed)."""
    def plot(results):
        runs = _pairs(results).get(name, {"reference": [], "alternative": []})
        curves = {_who(choice, name): {s: supervised.metrics(rs, s) for s in supervised.SETTINGS
                                       if any(r.config.informative == s for r in rs)} for choice, rs in runs.items()}
        return plots.plot_supervised_choices(curves, supervised.FAMILIES, note=f"{name}: {_about(name)['about']}")
    return plot


def _variance(name: str):
    """Fig. 8's variance against n under both seeds, each cost with its fits."""
    def plot(results):
        runs = _pairs(results).get(name, {"reference": [], "alternative": []})
        curves = {f"{_who(choice, name)}: {cost}": c for choice, rs in runs.items()
                  for cost, c in barren_plateau.curves(rs).items()}
        return plots.plot_variance_scaling(curves, samples=runs["reference"][0].config.agents if runs["reference"]
                                           else None)
    return plot


FIGURES = {"returns": _returns, "accuracy": _accuracy, "variance": _variance}
UQC_C = ("C500_100", "C1000", "C2500", "C5000")  # Tables 4 and 5's other target periods (params/robustness.yaml)
UQC_PERIODS = tuple(f"uqc_{c}" for c in UQC_C)
VARIANT_OF = {  # panel -> its variant; the figure each kind of study draws (the variants file names the study)
    f"robust_{name}_{figure}": name
    for figure, names in (("returns", ("seed_1", "seed_1_ablation", "encoding_atan", "encoding_atan_ablation",
                                       "truncation", "agents_23", "agents_74",
                                       "agents_46", "agents_39",
                                       "observables", *UQC_PERIODS, *(f"entanglement_{c}" for c in UQC_C),
                                       "seed_1_entanglement")),
                          ("variance", ("seed_1_plateau",)),
                          ("accuracy", ("data_seed_1", "data_seed_2", "data_seed_3", "data_seed_4",
                                        "shared_batches", "epochs_10", "epochs_25", "epochs_100")))
    for name in names
}
PANELS = {panel: FIGURES[panel.rsplit("_", 1)[-1]](name) for panel, name in VARIANT_OF.items()}


def panels(results, out, names=None):
    """Save one figure per variant present (of ``names``, default all); returns the files written. PNG only:
    these are the robustness page's diagnostics, not the paper's figures, and their PDFs would be a twelfth of
    the reference's weight (docs/commands.md#weight)."""
    present = _pairs(results)
    names = [n for n in names or PANELS if n not in PANELS or VARIANT_OF[n] in present]
    return draw(PANELS, results, out, names, pdf=False) if names else []


def claims(results) -> list[Verdict]:
    """Per variant, every row its base study gives (or those of its ``claims``), judged on the alternative's
    runs and, for a ``pool`` variant, on both runs' agents together, each with the reference's verdict on
    the reference's runs beside it (``details``: reference, agreement). A variant of some runs (``only``)
    gives only the rows those runs can judge."""
    out, judged_before = [], {}  # the reference's runs of one study, judged once for all its variants
    for name, runs in _pairs(results).items():
        about = _about(name)
        base, keep = BASES[about["study"]], about.get("claims")
        judged = {name: base.claims(runs["alternative"])}
        if about.get("pool"):
            judged[f"{name}, {POOLED}"] = base.claims(pooled(runs))
        seen = (about["study"], tuple(r.key for r in runs["reference"]))
        if seen not in judged_before:
            rows = base.claims(runs["reference"])
            judged_before[seen] = dict(zip(V.row_keys(rows), rows))
        reference = judged_before[seen]
        # a rerun of some runs (``only``, or a variant not run in full yet) leaves to the reference the rows
        # that need the others: the reference's same runs cannot judge them either
        some = "only" in about or bool(runs["missing"])
        out += [_against(v, reference.get(key), choice, about["study"], key, subset=some)
                for choice, rows in judged.items() for key, v in zip(V.row_keys(rows), rows)
                if (keep is None or v.claim in keep) and not (some and _unjudged(reference.get(key)))]
    return stopping_rule([_reread(v) for v in out])


def _reread(v: Verdict) -> Verdict:
    """A variant that reads the reference's own training at another point (``reread``: the epoch variants) is no
    independent evidence: its rows say so and stay out of the robustness counts (details.counted False)."""
    reread = _about(v.choice.split(",")[0]).get("reread")
    if not reread:
        return v
    return replace(v, headline=f"the same runs read again ({reread}), not counted: {v.headline}",
                   details={**v.details, "counted": False, "reread": reread})


def stopping_rule(rows: list[Verdict]) -> list[Verdict]:
    """The one stopping rule (docs/study.md#s11): every pooled judgement of a reference row (a second seed, more
    agents) is a look, counted in the variants file's order; a row gets MAX_LOOKS. A look past them is shown,
    marked "not counted", and stays out of the robustness counts; details carry look and counted."""
    seen: dict[tuple, int] = {}
    out = []
    for v in rows:
        if not v.choice.endswith(f", {POOLED}"):
            out.append(v)
            continue
        key = (v.details.get("study"), tuple(v.details.get("row", ())))
        look = seen[key] = seen.get(key, 0) + 1
        counted = look <= MAX_LOOKS
        note = "" if counted else f"look {look} of {MAX_LOOKS} allowed, not counted: "
        out.append(replace(v, headline=note + v.headline,
                           details={**v.details, "look": look, "looks_allowed": MAX_LOOKS, "counted": counted}))
    return out


def _unjudged(v: Verdict | None) -> bool:
    """A row its runs cannot judge at all (the runs it needs are absent or too short: no bootstrap), not one
    judged and left undecided."""
    return v is None or (v.outcome == V.UNKNOWN and v.robustness is None)


SUBSET = "on these runs only"  # a reference verdict judged on a variant's subset of the study's runs says so


def _against(alt: Verdict, ref: Verdict | None, name: str, study: str = "", key: tuple = (),
             subset: bool = False) -> Verdict:
    """The alternative's verdict on one row, with the reference's beside it and whether they agree; ``subset``:
    the reference's verdict is on the variant's runs only, not the reference row's, and is labelled so."""
    ref_outcome = ref.outcome if ref is not None else V.UNKNOWN
    if alt.outcome == ref_outcome:
        agreement = "undecided" if alt.outcome == V.UNKNOWN else "agrees"
    elif V.UNKNOWN in (alt.outcome, ref_outcome):
        agreement = "decides" if ref_outcome == V.UNKNOWN else "leaves open"
    else:
        agreement = "differs"
    where = f", {SUBSET}" if subset else ""
    headline = f"{name}: {agreement} (reference{where}: {ref_outcome}); {alt.headline}"
    ref_label = (ref.label if ref is not None else V.UNKNOWN) + (f" ({SUBSET})" if subset else "")
    details = {"reference": ref_outcome, "reference_label": ref_label, "subset": subset,
               "agreement": agreement, "about": _about(name.split(",")[0])["about"],
               "study": study, "row": list(key), "alternative": alt.details,
               "reference_details": ref.details if ref is not None else {}}
    return replace(alt, headline=headline, details=details, choice=name)


# --------------------------------------------------------------------------- every reference row's cover

def _why_not(study: str, rerun: dict[str, set]) -> str:
    """Why a reference row has no verdict under another choice: the variants that would rerun it and have not
    run yet, in the variants file's order (docs/study.md#s11 gives their compute), or that none exists."""
    waiting = [n for n, v in _variants().items() if v.get("study") == study and n not in rerun.get(study, ())]
    if study in rerun:
        why = f"not rerun: the variants of {study} here ({', '.join(sorted(rerun[study]))}) give no such row"
    else:
        why = "not rerun: no variant of params/robustness.yaml reruns this study"
    return why + (f"; not run yet: {', '.join(waiting)} (docs/study.md#s11)" if waiting else "")


def cover(loaded: list[tuple[str, list[dict]]]) -> list[str]:
    """summary.md's robustness table: every reference row (of the other notebooks' claims.json) with its verdict
    under each variant that reruns it and whether it agrees, or why none does; then what each variant changed."""
    others = [r for name, rows in loaded if name == NAME for r in rows]
    by_row: dict[tuple, list[dict]] = {}
    rerun: dict[str, set] = {}
    for r in others:
        by_row.setdefault((r["details"].get("study"), *r["details"].get("row", ())), []).append(r)
        rerun.setdefault(r["details"].get("study"), set()).add(r["choice"].split(",")[0])
    lines = ["| claim row | notebook | reference | under another seed or choice |", "|---|---|---|---|"]
    for name, rows in loaded:
        for r in rows:
            if name == NAME or r.get("choice"):
                continue
            alts = by_row.get((name, *r.get("row", ())), [])
            cell = "; ".join(f"{a['choice']}: {a['verdict']} ({a['details']['agreement']})" for a in alts)
            lines.append(f"| {r['claim']} | {name} | {r['verdict']} | {cell or _why_not(name, rerun)} |")
    used = sorted({v for names in rerun.values() for v in names})
    return lines + ([""] + [f"- `{v}` ({_about(v)['study']}): {_about(v)['about']}" for v in used] if used else [])


# --------------------------------------------------------------------------- the notebook's text

CIRCUITS_HEADING = "The circuits of the rerun studies"
CAPTIONS = (
    Caption("A second seed: target_period (Fig. 5) with seed 1", ("robust_seed_1_returns",),
            look="""
            The same four target periods C per environment, trained from master seed 1 (dashed) beside the
            reference's seed 0 (solid): every agent draws its environment, actions and initial parameters anew.
            Claim 6 survives the seed where the ordering of the curves in C stays the same.
            """),
    Caption("A second seed: scaling_ablation (Fig. 3, 4) with seed 1", ("robust_seed_1_ablation_returns",),
            look="""
            The sixteen models of the ablation trained from master seed 1 (dashed) beside seed 0 (solid). Its rows
            are judged on seed 1 alone and on both seeds' agents together (20 per model, rows marked pooled): a
            verdict that holds on one seed and is undecided on the other is one the agents cannot yet settle.
            """),
    Caption("A second seed: barren_plateau (Fig. 8) with seed 1", ("robust_seed_1_plateau_variance",),
            look="""
            Another 1000 parameter sets per n: the variance of the first-step gradient norm and both fits, per cost
            and seed. Claim 8 survives the seed where the global cost's variance still falls exponentially and the
            local one's more slowly.
            """),
    Caption("The authors' later encoding: scaling_ablation (Fig. 3) and target_period (Fig. 5), CartPole-v0",
            ("robust_encoding_atan_ablation_returns", "robust_encoding_atan_returns"),
            look="""
            The CartPole-v0 Skolik models with the encoding angle of the code that made the paper's CartPole figures,
            lambda * arctan(s) (solid, the reference), and with the authors' later atan(lambda * arctan(s)) (dashed),
            which bounds the angle to +-pi/2 and so keeps input scaling from raising the encoding's frequency. Every
            CartPole Skolik verdict of claims 1 to 6 is judged under both.
            """),
    Caption("Time-limit truncation bootstrapped: scaling_ablation (Fig. 3), CartPole-v0",
            ("robust_truncation_returns",),
            look="""
            The four CartPole models with trainable output scaling (the ones that learn, so the only ones that reach
            the 200-step limit), with the time limit as a terminal transition, as the authors' gym had it (solid),
            and bootstrapped through it, as modern DQN does (dashed). The claims that compare these models (input
            scaling, data re-uploading, gradient shapes) should not depend on the choice.
            """),
    Caption("More agents: claim 3's Acrobot-v1 pair with input scaling", ("robust_agents_23_returns",),
            look="""
            The re-uploading and baseline models with input and output scaling on Acrobot-v1, 13 more agents each
            (agents 10 to 22 of seed 0, dashed) beside the reference's 10 (solid). The power column asked for 23
            agents per arm; the pooled rows judge all 23.
            """),
    Caption("More agents again: claim 3's Acrobot-v1 pair with input scaling, 74 per arm",
            ("robust_agents_74_returns",),
            look="""
            The same two models, 64 more agents each (agents 10 to 73 of seed 0, dashed) beside the reference's 10
            (solid). With 23 per arm the pair stayed undecided, and the power column then asked for 74; the pooled
            rows judge all 74. Agents 10 to 22 are agents_23's: an agent's numbers do not depend on its stack.
            """),
    Caption("More agents: claim 2's CartPole-v0 re-uploading pair", ("robust_agents_46_returns",),
            look="""
            The re-uploading model with output scaling on CartPole-v0, with and without input scaling, 36 more agents
            each (agents 10 to 45 of seed 0, dashed) beside the reference's 10 (solid). The power column asked for
            46 agents per arm to decide the seed-0 pair; the pooled rows judge all 46.
            """),
    Caption("More agents: claim 7's Acrobot-v1 partial-encoding runs", ("robust_agents_39_returns",),
            look="""
            The 2- and 4-qubit partial-encoding UQC models on Acrobot-v1, with and without the CZ ring, 29 more
            agents each (agents 10 to 38 of seed 0, dashed) beside the reference's 10 (solid). The power column
            asked for 39 agents per arm to tell the CZ runs from the learned line; the pooled rows judge all 39.
            """),
    Caption("Table 5's Acrobot-v1 observables: qubit_scaling (Fig. 9), n = 2 to 8", ("robust_observables_returns",),
            look="""
            Table 5 measures (Z_0, Z_1...Z_{n-2}, Z_{n-1}): the first qubit, the product of the middle ones and the
            last. The reference follows the authors' code's balanced groups. The two agree at n = 2 and 4, so only
            n = 6 and 8 are rerun (dashed). Claim 9 on Acrobot-v1 should not depend on the choice.
            """),
    Caption("Tables 4 and 5's target periods: qubit_scaling (Fig. 9), n = 2 to 8",
            tuple(f"robust_{name}_returns" for name in UQC_PERIODS),
            look="""
            Tables 4 and 5 give the UQC studies Table 3's target periods: C = 1, 500, 1000, 2500 on CartPole-v0 and
            100, 1000, 2500, 5000 on Acrobot-v1. The reference runs one value per environment (C = 1 and 250, as
            scaling_ablation); each figure reruns n = 2 to 8 under one other C (dashed). Claim 9 should hold under
            every C if it is a statement about the qubit count.
            """),
    Caption("Tables 4 and 5's target periods and a second seed: entanglement (Fig. 7)",
            (*(f"robust_entanglement_{c}_returns" for c in UQC_C), "robust_seed_1_entanglement_returns"),
            look="""
            The 2- and 4-qubit UQC models, full and partial encoding, with and without the CZ ring, under each other
            target period of Table 4 (dashed); then every entanglement run again from master seed 1. Claim 7 (partial
            encoding needs entanglement, full encoding does not) should survive both.
            """),
    Caption("Five datasets: supervised (Fig. 10) with data seeds 1 to 4",
            tuple(f"robust_data_seed_{k}_accuracy" for k in range(1, 5)),
            look="""
            The reference draws one make_classification dataset per n (from the master seed); each data seed draws
            another, with the same models and shuffles. The spread of the final validation accuracies over the
            five datasets is the dataset's own variance, which no single dataset's verdict knows.
            """),
    Caption("Shared batches and the epoch count: supervised (Fig. 10)",
            ("robust_shared_batches_accuracy", "robust_epochs_10_accuracy", "robust_epochs_25_accuracy",
             "robust_epochs_100_accuracy"),
            look="""
            The paper gives neither the epochs nor whether the models of one n see the same mini-batches. The
            reference trains 50 epochs with each model's own batch order; here every model sees the same batches,
            and training stops at 10, 25 or 100 epochs.
            """),
)
CLAIMS_HEADING = "Claims under each alternative, beside the reference's verdict"
