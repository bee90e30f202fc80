"""Sweeps: a ``params/<name>.yaml`` file and a profile expanded into typed run specs.

File format (top-level keys ``kind``, ``description``, ``defaults``, ``groups``,
``profiles``)::

    kind: dqn
    description: Fig. 3 and 4
    defaults: {agents: 10, model: {n_qubits: 4}}
    groups:                       # ordered; one group = one panel
      CartPole-v0:
        set: {env: CartPole-v0}
        vary:                     # cross product, in axis order
          model.family: [skolik_baseline, skolik_reuploading]
          n: [{label: "2", set: {model: {n_qubits: 2}}}]
    profiles:
      paper: {}
      quick: {defaults: {agents: 3}, groups: {CartPole-v0: {set: {...}, vary: {...}}}, only: [CartPole-v0]}

Merge order for one run: defaults <- profile.defaults <- group.set <-
profile.groups[g].set <- axis values (axis order) <- overrides; an override naming an axis
replaces that axis' values (and labels), one touching a key an axis varies is an error. Every run's
config goes through :func:`study.base.config.from_dict`, so bad input fails here,
before any compute, naming the run, the key and the value.

The file is read by :mod:`study.pipeline.sweep_file`, overrides merge through :mod:`study.pipeline.overrides`,
the runs are :mod:`study.pipeline.specs`, and a variants file (no ``kind``) goes to :mod:`study.pipeline.variants`.
"""
from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..base.config import ConfigError, from_dict
from ..records.devices import resolve
from ..records.kinds import config_class
from ..records.kinds import kind as run_kind
from .overrides import deep_merge, dotted, expand_dotted, nested_overrides
from .specs import RunSpec, Sweep, select
from .sweep_file import SweepError, check_keys, mapping, read_params
from .variants import load_variants

PROFILE_KEYS = ("description", "defaults", "groups", "only")
GROUP_KEYS = ("description", "set", "vary")
PROFILE_GROUP_KEYS = ("set", "vary")
COMPOUND_KEYS = ("label", "set")


def _axis_items(axis: str, values: Any, where: str) -> list[tuple[Any, dict]]:
    """(tag, partial config) per value of one vary axis."""
    if not isinstance(values, list) or not values:
        raise SweepError(f"{where}: vary.{axis}: expected a non-empty list of values, got {values!r}")
    items, seen = [], set()
    for i, v in enumerate(values):
        if isinstance(v, dict):
            check_keys(v, COMPOUND_KEYS, f"{where}: vary.{axis}[{i}]")
            if "label" not in v or "set" not in v:
                raise SweepError(f"{where}: vary.{axis}[{i}]: a compound value needs both label and set, got {v!r}")
            tag, part = v["label"], expand_dotted(mapping(v["set"], f"{where}: vary.{axis}[{i}].set"))
        else:
            tag, part = v, dotted(axis, v)
        marker = repr(tag)
        if marker in seen:
            raise SweepError(f"{where}: vary.{axis}: value {tag!r} appears twice")
        seen.add(marker)
        items.append((tag, part))
    return items


def _leaves(d: Any, prefix: str = "") -> list[str]:
    """The dotted leaf keys of a nested mapping."""
    if not isinstance(d, dict) or not d:
        return [prefix.rstrip(".")] if prefix else []
    return [leaf for k, v in d.items() for leaf in _leaves(v, f"{prefix}{k}.")]


def _overlap(a: str, b: str) -> bool:
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


def _axis_overrides(vary: dict, overrides: Mapping[str, Any], where: str) -> tuple[dict, dict]:
    """(axes, overrides) of one group. An override naming an axis replaces its values, so tags and labels
    follow; one reaching into a key an axis varies otherwise would mislabel every run, so it is an error."""
    vary, replaced = dict(vary), []
    for key, value in overrides.items():
        if value is None or not isinstance(key, str):
            continue
        if key in vary:
            vary[key] = value if isinstance(value, list) else [value]
            replaced.append(key)
            continue
        for axis, values in vary.items():
            varied = [axis] + [leaf for v in values if isinstance(v, dict) and isinstance(v.get("set"), dict)
                               for leaf in _leaves(expand_dotted(v["set"]))]
            hit = [k for k in _leaves(dotted(key, expand_dotted(value))) if any(_overlap(k, x) for x in varied)]
            if hit:
                how = f"override the axis itself ({axis}=[...])" if len(varied) == 1 else "edit the sweep file"
                raise SweepError(f"override {key}={value!r}: {where}: sweep axis {axis!r} varies {hit[0]}; {how}")
    return vary, nested_overrides(overrides, tuple(replaced))


def _kind_name(p: Path, data: dict) -> str:
    if "kind" not in data:
        raise SweepError(f"{p.name}: missing key kind (one of the run kinds)")
    kind_name = data["kind"]
    if not isinstance(kind_name, str):
        raise SweepError(f"{p.name}: kind: expected a run kind name, got {kind_name!r}")
    run_kind(kind_name)  # unknown kinds fail naming the choices
    return kind_name


def _profile(p: Path, data: dict, groups: dict, profile: str) -> tuple[dict, dict, list | None]:
    """(defaults, groups, only) of one profile, every group it names checked."""
    profiles = mapping(data.get("profiles"), f"{p.name}: profiles")
    if profile not in profiles:
        known = ", ".join(profiles) or "(none)"
        raise SweepError(f"{p.name}: unknown profile {profile!r}; profiles: {known}")
    where_p = f"{p.name}: profiles.{profile}"
    prof = mapping(profiles[profile], where_p)
    check_keys(prof, PROFILE_KEYS, where_p)
    prof_defaults = expand_dotted(mapping(prof.get("defaults"), f"{where_p}.defaults"))
    prof_groups = mapping(prof.get("groups"), f"{where_p}.groups")
    only = prof.get("only")
    if only is not None and not isinstance(only, list):
        raise SweepError(f"{where_p}.only: expected a list of groups, got {only!r}")
    for where, names in ((f"{where_p}.groups", prof_groups), (f"{where_p}.only", only or [])):
        for g in names:
            if g not in groups:
                raise SweepError(f"{where}: unknown group {g!r}; groups: {', '.join(map(str, groups))}")
    return prof_defaults, prof_groups, only


def _group_axes(p: Path, g: str, grp: dict, pg: dict, where_p: str) -> tuple[dict, dict, dict]:
    """(vary, set, profile set) of group g: the file's axes with the profile's replacements."""
    where_g = f"{p.name}: group {g}"
    check_keys(grp, GROUP_KEYS, where_g)
    check_keys(pg, PROFILE_GROUP_KEYS, f"{where_p}.groups.{g}")
    vary = dict(mapping(grp.get("vary"), f"{where_g}: vary"))
    for axis, values in mapping(pg.get("vary"), f"{where_p}.groups.{g}.vary").items():
        if axis not in vary:
            raise SweepError(f"{where_p}.groups.{g}.vary: {axis!r} is not an axis of group {g}; "
                             f"axes: {', '.join(vary) or '(none)'}")
        vary[axis] = values
    return (vary, expand_dotted(mapping(grp.get("set"), f"{where_g}: set")),
            expand_dotted(mapping(pg.get("set"), f"{where_p}.groups.{g}.set")))


def load_sweep(path: str | Path, profile: str, overrides: Mapping[str, Any] | None = None,
               only: Sequence[str] = ()) -> Sweep:
    """Expand sweep file ``path`` under ``profile`` into typed runs, or those ``only`` selects (:func:`select`);
    all validation happens here."""
    p, data = read_params(path)
    if "variants" in data:
        return load_variants(p, data, profile, overrides or {}, only, load_sweep)
    kind_name = _kind_name(p, data)
    requested = dict(overrides or {})
    defaults = expand_dotted(mapping(data.get("defaults"), f"{p.name}: defaults"))
    groups = mapping(data.get("groups"), f"{p.name}: groups")
    if not groups:
        raise SweepError(f"{p.name}: groups: at least one group is needed")
    prof_defaults, prof_groups, profile_only = _profile(p, data, groups, profile)
    nested_overrides(overrides or {})  # every override key checked before any group
    cls = config_class(kind_name)
    runs: list[RunSpec] = []
    on_auto: set[int] = set()  # the runs (by id) with device auto, resolved by study.records.devices when known
    selected = [g for g in groups if profile_only is None or g in profile_only]
    for g in selected:
        where_g, where_p = f"{p.name}: group {g}", f"{p.name}: profiles.{profile}"
        vary, group_set, profile_set = _group_axes(p, g, mapping(groups[g], where_g),
                                      mapping(prof_groups.get(g), f"{where_p}.groups.{g}"), where_p)
        vary, over = _axis_overrides(vary, overrides or {}, where_g)
        base = deep_merge(deep_merge(deep_merge(defaults, prof_defaults), group_set), profile_set)
        axes = [(axis, _axis_items(axis, values, where_g)) for axis, values in vary.items()]
        for combo in itertools.product(*[items for _, items in axes]):
            cfg, tags = base, {}
            for (axis, _), (tag, part) in zip(axes, combo):
                cfg = deep_merge(cfg, part)
                tags[axis] = tag
            cfg = deep_merge(cfg, over)
            auto = cfg.get("device") == "auto"  # from the file or an override: chosen per run below
            cfg = {**cfg, "device": "cpu"} if auto else cfg
            spec_label = RunSpec(kind_name, g, tags, None).label
            try:
                typed = from_dict(cls, cfg)
            except ConfigError as e:
                raise SweepError(f"{p.name} [profile {profile}] run {spec_label}: {e}") from None
            runs.append(RunSpec(kind_name, g, tags, typed))
            if auto:
                on_auto.add(id(runs[-1]))
    runs = select(runs, only, p.stem) if only else runs
    pending = [s for s in runs if id(s) in on_auto]
    note = ""
    if pending:  # after the selection: only the runs that will run are timed
        chosen, note = resolve(pending)
        resolved = dict(zip(map(id, pending), chosen, strict=True))
        runs = [resolved.get(id(s), s) for s in runs]
    return Sweep(name=p.stem, kind=kind_name, description=str(data.get("description") or ""), profile=profile,
                 runs=tuple(runs), groups=tuple(selected), path=p, overrides=requested, note=note)
