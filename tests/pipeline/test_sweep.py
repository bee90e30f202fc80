"""Sweep files: expansion, merge order, profiles, overrides and validation messages."""
import copy

import pytest
import toykind  # noqa: F401  (registers the toy run kind; the tests folder is on sys.path, conftest.py)
import yaml

from study.base.config import ConfigError
from study.pipeline.sweep import load_sweep
from study.pipeline.sweep_file import SweepError, sweep_profiles

BASE = {
    "kind": "toy",
    "description": "toy panels",
    "defaults": {"agents": 2, "env": {"steps": 10}},
    "groups": {
        "Line-v0": {
            "set": {"env": {"id": "Line-v0"}},
            "vary": {
                "model.family": ["sgd", "momentum"],
                "n": [
                    {"label": "2", "set": {"model": {"width": 2, "features": ["a", "b"]}}},
                    {"label": "1", "set": {"model.width": 1, "model.features": ["a"]}},
                ],
            },
        },
        "Plane-v0": {"set": {"env.id": "Plane-v0"}, "vary": {"seed": [1, 2, 3]}},
    },
    "profiles": {
        "paper": None,
        "quick": {
            "defaults": {"agents": 1},
            "groups": {"Line-v0": {"set": {"env": {"steps": 3}}, "vary": {"model.family": ["momentum"]}}},
            "only": ["Line-v0"],
        },
    },
}


def write(tmp_path, data, name="toy_sweep"):
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def test_expansion_is_the_ordered_cross_product(tmp_path):
    sw = load_sweep(write(tmp_path, BASE), "paper")
    assert (sw.name, sw.kind, sw.profile, sw.description) == ("toy_sweep", "toy", "paper", "toy panels")
    assert sw.groups == ("Line-v0", "Plane-v0")
    assert [(r.group, r.tags) for r in sw.runs] == [
        ("Line-v0", {"model.family": "sgd", "n": "2"}),
        ("Line-v0", {"model.family": "sgd", "n": "1"}),
        ("Line-v0", {"model.family": "momentum", "n": "2"}),
        ("Line-v0", {"model.family": "momentum", "n": "1"}),
        ("Plane-v0", {"seed": 1}),
        ("Plane-v0", {"seed": 2}),
        ("Plane-v0", {"seed": 3}),
    ]
    r = sw.runs[1]
    assert isinstance(r.config, toykind.ToyConfig)
    assert (r.config.model.family, r.config.model.width, r.config.model.features) == ("sgd", 1, ("a",))
    assert r.config.env.id == "Line-v0" and r.config.env.steps == 10 and r.config.agents == 2
    assert [r.config.seed for r in sw.group("Plane-v0")] == [1, 2, 3]
    assert all(r.config.env.id == "Plane-v0" for r in sw.group("Plane-v0"))
    assert r.label == "Line-v0 family=sgd n=1"


def test_profile_merges_and_replaces_axes_and_restricts_groups(tmp_path):
    sw = load_sweep(write(tmp_path, BASE), "quick")
    assert sw.groups == ("Line-v0",)
    assert [r.tags for r in sw.runs] == [{"model.family": "momentum", "n": "2"}, {"model.family": "momentum", "n": "1"}]
    for r in sw.runs:
        # deep merge: profile sets env.steps, the group's env.id stays
        assert (r.config.agents, r.config.env.steps, r.config.env.id) == (1, 3, "Line-v0")
    assert sweep_profiles(write(tmp_path, BASE)) == ["paper", "quick"]


def test_merge_order(tmp_path):
    data = {
        "kind": "toy",
        "defaults": {"agents": 9, "batch": 9, "seed": 9, "sleep": 9.0, "model": {"lr": 9.0}, "env": {"steps": 9}},
        "groups": {
            "g": {
                "set": {"seed": 7, "sleep": 7.0, "model": {"lr": 7.0}, "env": {"steps": 7}},
                "vary": {
                    "model.lr": [5.0],
                    "second": [{"label": "x", "set": {"model": {"lr": 4.0}}}],
                },
            }
        },
        "profiles": {
            "p": {
                "defaults": {"batch": 8, "seed": 8, "sleep": 8.0, "model": {"lr": 8.0}, "env": {"steps": 8}},
                "groups": {"g": {"set": {"sleep": 6.0, "model": {"lr": 6.0}, "env": {"steps": 6}}}},
            }
        },
    }
    (r,) = load_sweep(write(tmp_path, data), "p", overrides={"env.steps": 3, "agents": None}).runs
    c = r.config
    # defaults < profile.defaults < group.set < profile group set < axes (in order) < overrides
    assert (c.agents, c.batch, c.seed, c.sleep, c.model.lr, c.env.steps) == (9, 8, 7, 6.0, 4.0, 3)
    (r,) = load_sweep(write(tmp_path, data), "p").runs
    assert r.config.env.steps == 6
    with pytest.raises(SweepError, match="varies model.lr"):  # it would mislabel the run
        load_sweep(write(tmp_path, data), "p", overrides={"model": {"lr": 3.0}})


def test_overrides_apply_to_every_run(tmp_path):
    sw = load_sweep(write(tmp_path, BASE), "paper", overrides={"agents": 5, "device": "cuda", "seed": 7,
                                                               "model": {"lr": 0.5}})
    assert {(r.config.agents, r.config.device, r.config.seed, r.config.model.lr) for r in sw.runs} == {
        (5, "cuda", 7, 0.5)}
    # the seed override replaces the Plane-v0 seed axis, so its tags follow
    assert [r.tags["seed"] for r in sw.group("Plane-v0")] == [7]


def _with(path, value):
    """A deep copy of BASE with the slash-separated ``path`` set to ``value``."""
    data = copy.deepcopy(BASE)
    *parents, last = path.split("/")
    node = data
    for k in parents:
        if node.get(k) is None:
            node[k] = {}
        node = node[k]
    node[last] = value
    return data


@pytest.mark.parametrize(
    "data, overrides, profile, expected",
    [
        (_with("colour", "red"), None, "paper", ["unknown key 'colour'", "red"]),
        (BASE, None, "fast", ["unknown profile 'fast'", "paper, quick"]),
        (_with("profiles/quick/groups/Cube-v0", {"set": {}}), None, "quick", ["unknown group 'Cube-v0'", "Line-v0"]),
        (_with("profiles/quick/only", ["Cube-v0"]), None, "quick", ["only", "unknown group 'Cube-v0'"]),
        (_with("profiles/quick/agents", 3), None, "quick", ["profiles.quick", "unknown key 'agents'", "3"]),
        (_with("groups/Plane-v0/sets", {}), None, "paper", ["group Plane-v0", "unknown key 'sets'"]),
        (_with("profiles/quick/groups/Line-v0/vary", {"model.famly": ["sgd"]}), None, "quick",
         ["'model.famly' is not an axis", "model.family, n"]),
        (_with("groups/Plane-v0/set/model", {"widht": 2}), None, "paper",
         ["run Plane-v0 seed=1", "unknown key model.widht", "2"]),
        (BASE, {"agents": "two"}, "paper", ["run Line-v0 family=sgd n=2", "agents", "'two'"]),
        (BASE, {"batch": -4}, "paper", ["batch=-4", "must be positive"]),
        (_with("groups/Plane-v0/set/env.id", "Cube-v0"), None, "paper",
         ["run Plane-v0 seed=1", "env.id", "'Cube-v0'"]),
        (BASE, {"model.lr": "fast"}, "paper", ["model.lr", "'fast'"]),
        (_with("groups/Plane-v0/vary/seed", [1, 1]), None, "paper", ["vary.seed", "1", "twice"]),
        (_with("groups/Plane-v0/vary/n", [{"set": {}}]), None, "paper", ["vary.n[0]", "label and set"]),
        (_with("groups/Plane-v0/vary/seed", 4), None, "paper", ["vary.seed", "list", "4"]),
        (_with("kind", "nonsense"), None, "paper", ["kind='nonsense'", "toy"]),
    ],
)
def test_validation_names_the_key_and_value(tmp_path, data, overrides, profile, expected):
    with pytest.raises(ConfigError) as e:
        load_sweep(write(tmp_path, data), profile, overrides=overrides)
    msg = str(e.value)
    for part in expected:
        assert part in msg, msg
    assert "\n" not in msg


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(SweepError, match="no such file"):
        load_sweep(tmp_path / "nothere.yaml", "paper")
    (tmp_path / "bad.yaml").write_text("kind: [unclosed\n")
    with pytest.raises(SweepError, match="not valid YAML"):
        load_sweep(tmp_path / "bad.yaml", "paper")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(SweepError, match="expected a mapping"):
        load_sweep(tmp_path / "list.yaml", "paper")


def test_name_without_suffix_resolves_under_params(tmp_path, monkeypatch):
    (tmp_path / "params").mkdir()
    write(tmp_path / "params", BASE, name="panels")
    monkeypatch.chdir(tmp_path)
    assert len(load_sweep("panels", "quick").runs) == 2


def test_exponent_numbers_read_as_yaml_1_2_and_integral_floats_fill_integer_keys(tmp_path):
    from study.cli import parse_overrides

    assert parse_overrides(["model.lr=1e-3", "batch=1e1", "sleep=2.5E0", "tag=1e"]) == {
        "model.lr": 0.001, "batch": 10.0, "sleep": 2.5, "tag": "1e"}
    p = tmp_path / "exp.yaml"
    p.write_text(write(tmp_path, BASE).read_text().replace("steps: 10", "steps: 1e1"))
    cfg = load_sweep(p, "paper", overrides={"model.lr": 1e-3, "batch": 1e1}).runs[0].config
    assert (cfg.env.steps, cfg.batch, cfg.model.lr) == (10, 10, 0.001)
    assert isinstance(cfg.batch, int) and isinstance(cfg.env.steps, int)
    with pytest.raises(ConfigError, match="batch: expected an integer, got 2.5"):
        load_sweep(p, "paper", overrides={"batch": 2.5})
