"""The robustness study (docs/study.md#s11): a variants file expands into the reference's runs and the
alternative's, tagged; rows under another choice say whether they agree and stay out of the reference's counts."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml

from study.base.paths import params_file
from study.judging import claims_table
from study.judging import verdict as V
from study.pipeline.sweep import load_sweep
from study.pipeline.sweep_file import SweepError
from study.studies import robustness


def test_the_variants_expand_into_tagged_reference_and_alternative_runs():
    sweep = load_sweep(params_file("robustness"), "smoke")
    base = load_sweep(params_file("target_period"), "smoke")
    seed = [r for r in sweep.runs if r.tags["pair"] == "seed_1"]
    ref = [r.config for r in seed if r.tags["choice"] == "reference"]
    alt = [r.config for r in seed if r.tags["choice"] == "alternative"]
    assert ref == [r.config for r in base.runs]
    assert alt == [replace(c, seed=1) for c in ref]
    trunc = [r for r in sweep.runs if r.tags["pair"] == "truncation"]
    assert len(trunc) == 8 and all(r.group == "CartPole-v0" and r.config.model.output_scaling for r in trunc)
    assert [r.config.dqn.bootstrap_truncation for r in trunc] == [False] * 4 + [True] * 4


def _file(tmp_path, variants, profiles=None):
    p = tmp_path / "rob.yaml"
    p.write_text(yaml.safe_dump({"variants": variants, "profiles": profiles or {"smoke": {}}}))
    return p


@pytest.mark.parametrize("variants, profiles, words", [
    ({"a": {"study": "target_period", "set": {"seed": 1}, "colour": 3}}, None, "unknown key 'colour'"),
    ({"a": {"study": "target_period", "set": {}}}, None, "changes nothing"),
    ({"a": {"study": 7, "set": {"seed": 1}}}, None, "study: expected a study's name"),
    ({"a": {"study": "target_period", "set": {"seed": 1}}}, {"smoke": {"variants": ["b"]}}, "unknown variant 'b'"),
    ({"a": {"study": "target_period", "set": {"sed": 1}}}, None, "sed"),
])
def test_a_bad_variants_file_is_one_line_naming_the_key(tmp_path, variants, profiles, words):
    with pytest.raises(SweepError, match=words):
        load_sweep(_file(tmp_path, variants, profiles), "smoke")


def test_a_variants_file_names_studies_not_runs(tmp_path):
    p = tmp_path / "both.yaml"
    p.write_text(yaml.safe_dump({"kind": "dqn", "variants": {}, "profiles": {"smoke": {}}}))
    with pytest.raises(SweepError, match="'kind' and 'variants' do not go together"):
        load_sweep(p, "smoke")


def _verdict(outcome: str, env: str = "CartPole-v0") -> V.Verdict:
    return V.Verdict("6", "Larger C -> slower convergence", env, outcome, "rho -1.00")


KEY = V.row_keys([_verdict(V.HOLDS)])[0]  # the row key of _verdict's row


def test_a_row_is_told_apart_from_the_row_of_the_pairs_it_left_out_and_from_repeats():
    rows = [_verdict(V.HOLDS), replace(_verdict(V.UNKNOWN), details={"left_out": ["a vs b"]}), _verdict(V.HOLDS)]
    keys = V.row_keys(rows)
    assert len(set(keys)) == 3 and keys[0][-1] == 1 and keys[2][-1] == 2 and keys[1][-2] is True
    assert [r["row"] for r in V.records(rows, "paper")] == [list(k) for k in keys]  # claims.json names them so


@pytest.mark.parametrize("ref, alt, agreement", [
    (V.HOLDS, V.HOLDS, "agrees"), (V.HOLDS, V.UNKNOWN, "leaves open"), (V.UNKNOWN, V.UNKNOWN, "undecided"),
    (V.HOLDS, "does not hold", "differs"), (None, V.HOLDS, "decides"), (V.UNKNOWN, "does not hold", "decides"),
])
def test_a_row_under_another_choice_says_whether_it_agrees(ref, alt, agreement):
    row = robustness._against(_verdict(alt), None if ref is None else _verdict(ref), "seed_1")
    assert row.choice == "seed_1" and row.outcome == alt and row.details["agreement"] == agreement
    assert row.details["reference"] == (ref or V.UNKNOWN) and row.headline.startswith(f"seed_1: {agreement}")


def test_rows_under_another_choice_stay_out_of_the_reference_counts(tmp_path):
    ref, other = V.records([_verdict(V.HOLDS)], "paper")[0], robustness._against(_verdict(V.UNKNOWN), _verdict(V.HOLDS),
                                                                         "seed_1", "target_period", KEY).record("paper")
    text = "\n".join(claims_table.markdown_rows([ref, other]))
    counted = claims_table.tally([ref, other])
    assert counted.paper["holds"] == 1 and counted.paper["not enough data"] == 0 and counted.rows == 1
    assert claims_table.robustness_tally([ref, other]).startswith("1 robustness judgements")
    assert claims_table.CHOICE_HEADING in text
    summary = claims_table.robustness_summary([other])
    assert summary.startswith("1 reference rows were judged again under another seed or choice (1 judgements): 0 "
                              "agree under every rerun that decides them, 0 stay not enough data under all, and 1 move "
                              "under some rerun "
                              "(0 where a rerun decides what the reference left open, 1 where a rerun leaves open")
    assert "| 6. Larger C -> slower convergence [CartPole-v0] | holds | leaves open: not enough data under seed_1 |" \
           in summary.splitlines()
    with_reference = claims_table.robustness_summary([other], [("target_period", ref), ("entanglement", {
        **ref, "env": "Acrobot-v1"})])
    assert "1 row is not rerun (entanglement; summary.md says why)." in with_reference
    agreeing = robustness._against(_verdict(V.HOLDS), _verdict(V.HOLDS), "seed_1", "target_period", KEY).record("p")
    partial = robustness._against(_verdict(V.UNKNOWN), _verdict(V.UNKNOWN), "truncation", "target_period", KEY)
    both = claims_table.robustness_summary([agreeing, partial.record("p")])  # a partial rerun, undecided on its runs
    assert "1 reference rows" in both and "1 agree under every rerun that decides them, 0 stay" in both
    assert "|" not in both  # nothing moves: no table
    assert claims_table.robustness_summary([]).startswith("No row")


def test_where_changes_only_the_runs_its_selection_names():
    sweep = load_sweep(params_file("robustness"), "smoke")
    obs = [r for r in sweep.runs if r.tags["pair"] == "observables"]
    ref = {r.tags["qubits"]: r.config for r in obs if r.tags["choice"] == "reference"}
    alt = {r.tags["qubits"]: r.config for r in obs if r.tags["choice"] == "alternative"}
    assert set(ref) == set(alt) == {"2", "4", "6", "8"} and all(r.group == "Acrobot-v1" for r in obs)
    assert alt["2"] == ref["2"] and alt["4"] == ref["4"]  # Table 5 and the authors' code agree: one run each
    assert alt["6"].model.observables == ("Z0", "Z1Z2Z3Z4", "Z5") != ref["6"].model.observables
    assert alt["8"] == replace(ref["8"], model=replace(ref["8"].model, observables=("Z0", "Z1Z2Z3Z4Z5Z6", "Z7")))


@pytest.mark.parametrize("where, words", [
    ({"qubits=7": {"model.observables": ["Z0", "Z1", "Z2"]}}, "qubits=7: no run"),
    ({"qubits=6": {"model.observables": ["Z9", "Z1", "Z2"]}}, "where.qubits=6: model.observables"),
    ({"qubits=6": {"model.colour": 1}}, "colour"),
])
def test_a_bad_where_is_one_line_naming_the_selection(tmp_path, where, words):
    variants = {"a": {"study": "qubit_scaling", "where": where, "only": ["group=Acrobot-v1"]}}
    with pytest.raises(SweepError, match=words):
        load_sweep(_file(tmp_path, variants), "smoke")


class _Run:  # a stored run as the robustness study sees it: config, group, tags and metrics
    def __init__(self, spec, returns):
        self.spec, self.config, self.group, self.tags = spec, spec.config, spec.group, spec.tags
        self.kind, self.key, self.path, self.meta = "dqn", f"k{returns[0, 0]}", "", {}
        self.metrics = {"returns": returns, "loss": returns[:, :2], "wall_seconds": np.array(1.0)}


def test_pooled_runs_add_the_reruns_agents_to_the_references():
    sweep = load_sweep(params_file("robustness"), "smoke")
    specs = [s for s in sweep.runs if s.tags["pair"] == "seed_1"][:1]
    specs += [s for s in sweep.runs if s.tags["pair"] == "seed_1" and s.tags["choice"] == "alternative"][:1]
    ref, alt = _Run(specs[0], np.zeros((2, 3))), _Run(specs[1], np.ones((3, 3)))
    (both,) = robustness.pooled({"reference": [ref], "alternative": [alt]})
    assert both.config.agents == ref.config.agents + alt.config.agents and both.tags["choice"] == "pooled"
    assert both.config.seed == 0 and both.group == ref.group
    np.testing.assert_array_equal(both.metrics["returns"], np.vstack([np.zeros((2, 3)), np.ones((3, 3))]))
    assert float(both.metrics["wall_seconds"]) == 2.0
    assert robustness.pooled({"reference": [ref], "alternative": []}) == []  # no rerun of that run: nothing to pool


def test_the_cover_table_gives_every_reference_row_its_alternatives_or_why_none():
    (row,) = V.records([_verdict(V.HOLDS)], "paper")
    (alone,) = V.records([V.Verdict("7", "Partial encoding needs entanglement", "Acrobot-v1", V.HOLDS, "")])
    again = robustness._against(_verdict(V.HOLDS), _verdict(V.HOLDS), "seed_1", "target_period", KEY).record("paper")
    lines = robustness.cover([("target_period", [row]), ("entanglement", [alone]), ("robustness", [again])])
    assert len(lines) == 6  # header, rule, a line per reference row (not the robustness rows), what seed_1 is
    assert "| target_period | holds | seed_1: holds (agrees) |" in lines[2]
    assert "not rerun: no variant of params/robustness.yaml reruns this study; not run yet: " in lines[3]
    assert "entanglement_C1000" in lines[3] and "seed_1_entanglement" in lines[3]  # the file's, not yet run
    assert lines[5] == f"- `seed_1` (target_period): {robustness._about('seed_1')['about']}"


def test_every_variant_has_its_figure_and_a_caption():
    names = set(robustness._variants())
    assert set(robustness.VARIANT_OF.values()) == names
    captioned = {p for c in robustness.CAPTIONS for p in c.panels}
    assert captioned == set(robustness.PANELS)
    for panel, name in robustness.VARIANT_OF.items():  # the figure fits the study the variant reruns
        kind = {"supervised": "accuracy", "barren_plateau": "variance"}.get(robustness._about(name)["study"],
                                                                           "returns")
        assert panel == f"robust_{name}_{kind}"


def _full_metrics(rng, agents: int, steps: int, stops) -> dict:
    """Full DQN-like metrics: each agent's loss a curve of its own plus step noise, NaN after its stop."""
    level = rng.gamma(2.0, 1.0, (agents, 1)) * np.linspace(1, 3, steps)
    loss = level * (1 + 0.05 * rng.normal(size=(agents, steps)))
    norm = level * (1 + 0.05 * rng.normal(size=(agents, steps)))
    clock = np.tile(np.arange(steps, dtype=float), (agents, 1))
    for k, stop in enumerate(stops):
        loss[k, stop:], norm[k, stop:], clock[k, stop:] = np.nan, np.nan, np.nan
    return {"returns": rng.normal(0, 1, (agents, 7)), "train_env_step": clock, "loss": loss,
            "grad_norm_total": norm, "wall_seconds": np.array(2.0)}


@pytest.mark.parametrize("stops_a, stops_b, edges", [
    ((400, 200, 400), (400, 320), True),  # agents stop at block edges: the blocks hold the same agents throughout
    ((400, 213, 397), (371, 320), False),  # mid-block stops: the blocks they end in are approximate
])
def test_pooled_digests_give_the_digest_of_the_pooled_run(stops_a, stops_b, edges):
    """Episode data and per-agent blocks pool exactly; the mean over agents per block too where every agent
    has the whole block; the variance over agents misses only the within-block spread of the runs' means."""
    from study.records import digest
    from study.records.metrics import pool_agents

    rng = np.random.default_rng(3)
    a, b = _full_metrics(rng, 3, 400, stops_a), _full_metrics(rng, 2, 400, stops_b)
    whole = digest.make(pool_agents([a, b]))
    pooled = pool_agents([digest.make(a), digest.make(b)])
    assert set(pooled) == set(whole)
    for key in ("returns", "loss", "train_steps"):
        np.testing.assert_allclose(pooled[key], whole[key], rtol=1e-6)
    mean_err = np.abs(pooled["loss.agent_mean"] / whole["loss.agent_mean"] - 1)
    var_err = np.abs(pooled["grad_norm_total.agent_var"] / whole["grad_norm_total.agent_var"] - 1)
    assert np.nanmax(mean_err) < (1e-5 if edges else 0.2) and np.nanmedian(mean_err) < 1e-5
    assert np.nanmedian(var_err) < 0.01 and np.nanmax(var_err) < (0.05 if edges else 0.5)
    assert float(pooled["wall_seconds"]) == 4.0 and int(pooled["step_stride"]) == int(whole["step_stride"])


def test_a_partial_rerun_is_set_beside_the_reference_runs_it_reruns_only():
    sweep = load_sweep(params_file("robustness"), "smoke")
    specs = [s for s in sweep.runs if s.tags["pair"] == "seed_1"]
    ref = [_Run(s, np.zeros((2, 3))) for s in specs if s.tags["choice"] == "reference"]
    alt = [_Run(s, np.ones((2, 3))) for s in specs if s.tags["choice"] == "alternative"]
    runs = robustness._pairs(ref + alt[:3])["seed_1"]
    assert [r.spec for r in runs["reference"]] == [r.spec for r in ref[:3]] and len(runs["alternative"]) == 3
    assert robustness._pairs(ref) == {}  # nothing rerun yet: nothing to set beside the reference
    obs = [s for s in sweep.runs if s.tags["pair"] == "observables"]
    same = [_Run(s, np.zeros((2, 3))) for s in obs if s.tags["qubits"] in ("2", "4")]  # one run per n for both
    for r in same:
        r.key = str(r.config.model.n_qubits)
    assert robustness._pairs(same) == {}  # only the runs the variant leaves as they are: nothing to compare yet


def test_a_rerun_the_variant_leaves_unchanged_is_drawn_once():
    sweep = load_sweep(params_file("robustness"), "smoke")
    runs = [_Run(s, np.full((2, 30), -400.0 + i)) for i, s in enumerate(sweep.runs) if s.tags["pair"] == "observables"]
    for r in runs:  # n = 2, 4: the reference's own run under both choices
        r.key = r.key if r.tags["qubits"] in ("6", "8") else f"same{r.tags['qubits']}"
    fig = robustness._returns("observables")(runs)
    labels = [line.get_label() for ax in fig.axes for line in ax.get_lines() if not line.get_label().startswith("_")]
    changed = {r.tags["qubits"] for r in runs if r.tags["qubits"] in ("6", "8")}
    assert sum("; observables, " in label for label in labels) == len(changed) > 0
    assert sum("; reference, " in label for label in labels) == len({r.tags["qubits"] for r in runs})
    assert not any("choice =" in label or "alternative" in label for label in labels), labels


def test_a_rerun_of_some_runs_gives_only_the_rows_those_runs_can_judge(monkeypatch):
    """truncation reruns 4 of scaling_ablation's models: a row that needs the others (no such runs, no
    bootstrap) stays the reference's; seed_1 reruns every run, so its undecided rows are shown."""
    def claims(runs):
        return [replace(_verdict(V.HOLDS), robustness=0.9), V.unknown("1", "needs runs it lacks", "CartPole-v0",
                                                                      "no runs without output scaling")]
    monkeypatch.setitem(robustness.BASES, "scaling_ablation", type("Base", (), {"claims": staticmethod(claims)}))
    monkeypatch.setitem(robustness.BASES, "target_period", type("Base", (), {"claims": staticmethod(claims)}))
    sweep = load_sweep(params_file("robustness"), "smoke")
    runs = [_Run(s, np.full((2, 3), float(s.tags["choice"] == "alternative"))) for s in sweep.runs
            if s.tags["pair"] in ("truncation", "seed_1")]
    rows = {}
    for v in robustness.claims(runs):
        rows.setdefault(v.choice.split(",")[0], []).append(v.claim)
    assert rows["truncation"] == ["6"]
    assert sorted(set(rows["seed_1"])) == ["1", "6"]


def test_a_variant_not_run_in_full_gives_only_the_rows_its_runs_can_judge(monkeypatch):
    """seed_1 with one rerun still missing is judged like a rerun of some runs: the row its present runs
    cannot judge (no bootstrap) stays the reference's, instead of reading as a rerun that left it undecided."""
    def claims(runs):
        return [replace(_verdict(V.HOLDS), robustness=0.9), V.unknown("1", "needs runs it lacks", "CartPole-v0",
                                                                      "no runs without output scaling")]
    monkeypatch.setitem(robustness.BASES, "target_period", type("Base", (), {"claims": staticmethod(claims)}))
    sweep = load_sweep(params_file("robustness"), "smoke")
    runs = [_Run(s, np.full((2, 3), float(s.tags["choice"] == "alternative"))) for s in sweep.runs
            if s.tags["pair"] == "seed_1"]
    missing = next(r for r in runs if r.tags["choice"] == "alternative")
    partial = [r for r in runs if r is not missing]
    assert robustness._pairs(partial)["seed_1"]["missing"] and not robustness._pairs(runs)["seed_1"]["missing"]
    assert sorted({v.claim for v in robustness.claims(partial)}) == ["6"]
    assert sorted({v.claim for v in robustness.claims(runs)}) == ["1", "6"]


def test_the_stopping_rule_counts_every_pooled_look_and_no_more_than_two():
    """A second seed and more agents are looks alike: the third pooled judgement of a row is shown, marked, and
    stays out of the robustness counts (docs/study.md#s11)."""
    names = ["seed_1, pooled", "agents_23, pooled", "agents_74, pooled", "truncation"]
    rows = [robustness._against(_verdict(V.UNKNOWN), _verdict(V.UNKNOWN), n, "target_period", KEY) for n in names]
    judged = robustness.stopping_rule(rows)
    assert [r.details.get("look") for r in judged] == [1, 2, 3, None]
    assert [r.details.get("counted") for r in judged] == [True, True, False, None]
    assert judged[2].headline.startswith("look 3 of 2 allowed, not counted")
    summary = claims_table.robustness_summary([r.record("paper") for r in judged])
    assert summary.startswith("1 reference rows were judged again under another seed or choice (3 judgements)")
    assert "1 pooled looks past the stopping rule's 2 per row" in summary


def test_a_variant_that_reads_the_same_runs_again_is_not_counted():
    """epochs_10 reads the first 10 epochs of the reference's own 50-epoch training (the digests agree bit for
    bit): its rows say so and the robustness counts leave them out."""
    row = robustness._reread(robustness._against(_verdict(V.HOLDS), _verdict(V.UNKNOWN), "epochs_10", "supervised",
                                                 KEY))
    assert row.details["counted"] is False and row.headline.startswith("the same runs read again (the first 10")
    summary = claims_table.robustness_summary([row.record("paper")])
    assert "1 judgements read the reference's own runs again (epochs_10) and are not counted" in summary
    assert robustness._reread(robustness._against(_verdict(V.HOLDS), None, "seed_1", "x", KEY)).details.get(
        "counted") is None


def test_the_notebook_says_how_its_run_count_splits_into_reference_runs_and_reruns():
    from study.notebook import choice_counts, load

    said = choice_counts(load("robustness", "paper"))
    sweep = load("robustness", "paper")
    alt = [s for s in sweep.runs if s.tags["choice"] == "alternative"]
    assert f"{len(sweep.runs) - len(alt)} are the reference's runs" in said and f"{len(alt)} reruns" in said
    assert "distinct runs beyond the reference's own: the reruns)" in said
    assert choice_counts(load("target_period", "paper")) == ""
