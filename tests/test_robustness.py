"""The robustness study (docs/study.md#s11): a variants file expands into the reference's runs and the
alternative's, tagged; rows under another choice say whether they agree and stay out of the reference's counts."""
from __future__ import annotations

from dataclasses import replace

import pytest
import yaml

from study import claims_table
from study import verdict as V
from study.paths import params_file
from study.studies import robustness
from study.sweep import SweepError, load_sweep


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


@pytest.mark.parametrize("ref, alt, agreement", [
    (V.HOLDS, V.HOLDS, "agrees"), (V.HOLDS, V.UNKNOWN, "differs"), (V.UNKNOWN, V.UNKNOWN, "undecided"),
    (V.HOLDS, "does not hold", "differs"), (None, V.HOLDS, "differs"),
])
def test_a_row_under_another_choice_says_whether_it_agrees(ref, alt, agreement):
    row = robustness._against(_verdict(alt), None if ref is None else _verdict(ref), "seed_1")
    assert row.choice == "seed_1" and row.outcome == alt and row.details["agreement"] == agreement
    assert row.details["reference"] == (ref or V.UNKNOWN) and row.headline.startswith(f"seed_1: {agreement}")


def test_rows_under_another_choice_stay_out_of_the_reference_counts(tmp_path):
    ref, other = _verdict(V.HOLDS).record("paper"), robustness._against(_verdict(V.UNKNOWN), _verdict(V.HOLDS),
                                                                         "seed_1").record("paper")
    counts: dict = {}
    text = "\n".join(claims_table.markdown_rows([ref, other], counts))
    assert counts["holds"] == 1 and counts.get("not enough data", 0) == 0 and counts["choice"] == 1
    assert claims_table.CHOICE_HEADING in text
    sentence = claims_table.robustness_sentence([other])
    assert "1 rows were judged again: 0 agree" in sentence
    assert "[CartPole-v0] under seed_1: holds -> not enough data" in sentence
    assert claims_table.robustness_sentence([]).startswith("No row")
