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
"""
from __future__ import annotations

import contextlib
import copy
import itertools
import os
import re
import shlex
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from ..base.config import ConfigError, from_dict, to_dict
from ..base.paths import params_file, project_root
from ..records.devices import resolve
from ..records.kinds import config_class
from ..records.kinds import kind as run_kind
from ..records.preflight import fmt_bytes

TOP_KEYS = ("kind", "description", "defaults", "groups", "profiles", "variants")
VARIANT_KEYS = ("study", "about", "set", "where", "only", "pool", "claims", "reread")  # docs/study.md#s11
VARIANT_PROFILE_KEYS = ("description", "variants")
PROFILE_KEYS = ("description", "defaults", "groups", "only")
GROUP_KEYS = ("description", "set", "vary")
PROFILE_GROUP_KEYS = ("set", "vary")
COMPOUND_KEYS = ("label", "set")


class SweepError(ConfigError):
    """A sweep file, profile or override is malformed (subclass of ConfigError)."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its kind, panel (group), axis tags and typed config."""

    kind: str
    group: str
    tags: dict[str, Any]
    config: Any

    @property
    def short_tags(self) -> dict[str, Any]:
        """The axis tags with dotted axis names shortened to their last part, as labels and ``--only`` name them."""
        return {axis.rsplit(".", 1)[-1]: value for axis, value in self.tags.items()}

    @property
    def label(self) -> str:
        """``group axis=value ...`` with dotted axis names shortened to their last part."""
        return " ".join([self.group] + [f"{axis}={value}" for axis, value in self.short_tags.items()])

    def axis_label(self, key: str) -> str | None:
        """This run's label on axis ``key`` (its short name), or its group for ``group``; None off that axis."""
        if key == "group":
            return self.group
        value = self.short_tags.get(key)
        return None if value is None else str(value)


@dataclass(frozen=True)
class Sweep:
    """The runs of one sweep file under one profile, in file order."""

    name: str
    kind: str
    description: str
    profile: str
    runs: tuple[RunSpec, ...]
    groups: tuple[str, ...] = ()
    path: Path | None = None
    overrides: dict = field(default_factory=dict)
    note: str = ""  # what loading decided for the user, e.g. where ``device: auto`` put the runs

    def __len__(self) -> int:
        return len(self.runs)

    def __iter__(self):
        return iter(self.runs)

    def group(self, name: str) -> list[RunSpec]:
        return [r for r in self.runs if r.group == name]

    @property
    def shown_overrides(self) -> dict[str, Any]:
        """The overrides that change what this sweep computes, as figures, run_info.json and hints name them
        (a None value and the default ``device: cpu`` say nothing)."""
        return {k: v for k, v in self.overrides.items() if v is not None and not (k == "device" and v == "cpu")}


def resolve_sweep_path(path: str | Path) -> Path:
    """``path`` as given, else with ``.yaml`` added, else ``params/<path>.yaml`` in cwd or a parent, else (a bare
    name) in the project's own params/ (study.base.paths.project_root)."""
    p = Path(path)
    candidates = [p, p.with_name(p.name + ".yaml")]
    if not p.is_absolute():
        for base in [Path.cwd(), *Path.cwd().parents]:
            candidates += [base / "params" / p.name, base / "params" / (p.name + ".yaml")]
    for c in candidates:
        if c.is_file():
            return c
    if not p.is_absolute() and len(p.parts) == 1:  # a bare name: the project's own params/ (checkout or installed)
        with contextlib.suppress(FileNotFoundError):
            for c in (project_root() / "params" / p.name, project_root() / "params" / (p.name + ".yaml")):
                if c.is_file():
                    return c
    raise SweepError(f"sweep file {str(path)!r}: no such file")


MAX_YAML_BYTES = 1 << 20  # a sweep file is a few KiB
MAX_YAML_NODES = 100_000  # nodes of one document with every alias expanded (a sweep file has a few hundred)


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader that also reads YAML 1.2 floats such as ``1e6`` and ``1.0e-3``, refuses a key given
    twice in one mapping, and bounds what aliases expand to.

    PyYAML follows YAML 1.1, where a float needs a dot and a signed exponent, so ``1e6`` would
    otherwise arrive as the string ``'1e6'`` and fail a number field. It also keeps the last of two
    equal keys silently, and builds an alias bomb (a few lines, 10**9 items once expanded) that the
    first ``str`` or copy of it then expands in memory.
    """

    def compose_document(self):
        node = super().compose_document()
        _expanded_size(node, {}, set())
        return node

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":  # <<: *anchor; keys given after it override it
                    continue
                key = self.construct_object(key_node, deep=False)
                if isinstance(key, (str, int, float, bool)) or key is None:
                    if key in seen:
                        raise yaml.constructor.ConstructorError(
                            "while reading a mapping", node.start_mark, f"key {key!r} appears twice",
                            key_node.start_mark)
                    seen.add(key)
        return super().construct_mapping(node, deep)


def _expanded_size(node: yaml.Node, sizes: dict[int, int], open_: set[int]) -> int:
    """Nodes under ``node`` with every alias expanded; past MAX_YAML_NODES, or a recursive alias, a YAMLError."""
    if id(node) in sizes:
        return sizes[id(node)]
    if id(node) in open_:
        raise yaml.composer.ComposerError(None, None, "an alias refers to a node that contains it", node.start_mark)
    open_.add(id(node))
    size = 1
    if isinstance(node, yaml.SequenceNode):
        size += sum(_expanded_size(child, sizes, open_) for child in node.value)
    elif isinstance(node, yaml.MappingNode):
        size += sum(_expanded_size(k, sizes, open_) + _expanded_size(v, sizes, open_) for k, v in node.value)
    open_.discard(id(node))
    if size > MAX_YAML_NODES:
        raise yaml.composer.ComposerError(None, None, f"its aliases expand to more than {MAX_YAML_NODES:,} nodes",
                                          node.start_mark)
    sizes[id(node)] = size
    return size


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def load_yaml(text: str) -> Any:
    """Parse YAML text (sweep files and ``--set`` values) with :class:`_Loader`, at most MAX_YAML_BYTES."""
    if len(text) > MAX_YAML_BYTES:
        raise yaml.YAMLError(f"{fmt_bytes(len(text))} of text, more than the {fmt_bytes(MAX_YAML_BYTES)} "
                             f"a YAML input may have")
    return yaml.load(text, Loader=_Loader)  # _Loader is a SafeLoader: no arbitrary objects


def _read(path: str | Path) -> tuple[Path, dict]:
    p = resolve_sweep_path(path)
    try:
        with open(p, encoding="utf-8") as f:
            text = f.read(MAX_YAML_BYTES + 1)  # never more: a sweep file is small
            size = os.fstat(f.fileno()).st_size
        if len(text) > MAX_YAML_BYTES:
            raise SweepError(f"{p}: {fmt_bytes(max(size, len(text)))}, more than the {fmt_bytes(MAX_YAML_BYTES)} "
                             f"a sweep file may have")
        data = load_yaml(text)
    except (OSError, UnicodeDecodeError) as e:
        why = e.strerror if isinstance(e, OSError) else e.reason
        raise SweepError(f"{p}: cannot be read as text ({why})") from None
    except yaml.YAMLError as e:
        raise SweepError(f"{p}: not valid YAML: {yaml_error(e)}") from None
    if not isinstance(data, dict):
        raise SweepError(f"{p}: expected a mapping with keys {', '.join(TOP_KEYS)}, got {data!r}")
    _check_keys(data, TOP_KEYS, f"{p.name}")
    return p, data


def yaml_error(e: yaml.YAMLError) -> str:
    """One line with the line and column of a YAML syntax error."""
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    what = " ".join(str(getattr(e, "problem", None) or e).split())
    return f"line {mark.line + 1} column {mark.column + 1}: {what}" if mark is not None else what


def _check_keys(d: Mapping, allowed: tuple[str, ...], where: str) -> None:
    for k in d:
        if k not in allowed:
            raise SweepError(f"{where}: unknown key {k!r} (value {d[k]!r}); known keys: {', '.join(allowed)}")


def _mapping(value: Any, where: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise SweepError(f"{where}: expected a mapping, got {value!r}")
    return value


def sweep_profiles(path: str | Path) -> list[str]:
    """The profile names of a sweep file, in file order."""
    p, data = _read(path)
    return list(_mapping(data.get("profiles"), f"{p.name}: profiles"))


def dotted(key: str, value: Any) -> dict:
    """``("a.b.c", v)`` -> ``{"a": {"b": {"c": v}}}``."""
    out: Any = value
    for part in reversed(key.split(".")):
        if not part:
            raise SweepError(f"key {key!r}: empty part in dotted key")
        out = {part: out}
    return out


def expand_dotted(d: Any) -> Any:
    """Nest every dotted key of a (nested) mapping; field names never contain dots."""
    if not isinstance(d, dict):
        return d
    out: dict = {}
    for k, v in d.items():
        v = expand_dotted(v)
        piece = dotted(k, v) if isinstance(k, str) and "." in k else {k: v}
        out = deep_merge(out, piece)
    return out


def deep_merge(base: Mapping, top: Mapping) -> dict:
    """``top`` merged onto ``base``: mappings recursively, anything else replaced."""
    out = copy.deepcopy(dict(base))
    for k, v in top.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _axis_items(axis: str, values: Any, where: str) -> list[tuple[Any, dict]]:
    """(tag, partial config) per value of one vary axis."""
    if not isinstance(values, list) or not values:
        raise SweepError(f"{where}: vary.{axis}: expected a non-empty list of values, got {values!r}")
    items, seen = [], set()
    for i, v in enumerate(values):
        if isinstance(v, dict):
            _check_keys(v, COMPOUND_KEYS, f"{where}: vary.{axis}[{i}]")
            if "label" not in v or "set" not in v:
                raise SweepError(f"{where}: vary.{axis}[{i}]: a compound value needs both label and set, got {v!r}")
            tag, part = v["label"], expand_dotted(_mapping(v["set"], f"{where}: vary.{axis}[{i}].set"))
        else:
            tag, part = v, dotted(axis, v)
        marker = repr(tag)
        if marker in seen:
            raise SweepError(f"{where}: vary.{axis}: value {tag!r} appears twice")
        seen.add(marker)
        items.append((tag, part))
    return items


def _nested_overrides(overrides: Mapping[str, Any], skip: tuple[str, ...] = ()) -> dict:
    """Dotted overrides as one nested mapping, None values and ``skip`` keys left out."""
    over: dict = {}
    for k, v in overrides.items():
        if v is None or k in skip:
            continue
        if not isinstance(k, str):
            raise SweepError(f"override {k!r}: expected a (dotted) key name")
        over = deep_merge(over, dotted(k, expand_dotted(v)))
    return over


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
    return vary, _nested_overrides(overrides, tuple(replaced))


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
    profiles = _mapping(data.get("profiles"), f"{p.name}: profiles")
    if profile not in profiles:
        known = ", ".join(profiles) or "(none)"
        raise SweepError(f"{p.name}: unknown profile {profile!r}; profiles: {known}")
    where_p = f"{p.name}: profiles.{profile}"
    prof = _mapping(profiles[profile], where_p)
    _check_keys(prof, PROFILE_KEYS, where_p)
    prof_defaults = expand_dotted(_mapping(prof.get("defaults"), f"{where_p}.defaults"))
    prof_groups = _mapping(prof.get("groups"), f"{where_p}.groups")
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
    _check_keys(grp, GROUP_KEYS, where_g)
    _check_keys(pg, PROFILE_GROUP_KEYS, f"{where_p}.groups.{g}")
    vary = dict(_mapping(grp.get("vary"), f"{where_g}: vary"))
    for axis, values in _mapping(pg.get("vary"), f"{where_p}.groups.{g}.vary").items():
        if axis not in vary:
            raise SweepError(f"{where_p}.groups.{g}.vary: {axis!r} is not an axis of group {g}; "
                             f"axes: {', '.join(vary) or '(none)'}")
        vary[axis] = values
    return (vary, expand_dotted(_mapping(grp.get("set"), f"{where_g}: set")),
            expand_dotted(_mapping(pg.get("set"), f"{where_p}.groups.{g}.set")))


def select(runs: list[RunSpec], only: Sequence[str], name: str) -> list[RunSpec]:
    """The runs kept by ``AXIS=V1,V2`` items (axis short names as in run labels, or ``group``): the values named
    for one axis add up, also over repeated items; different axes narrow down. A value no run has is an error."""
    wanted: dict[str, list[str]] = {}
    for item in only:
        key, sep, text = item.partition("=")
        values = [v.strip() for v in text.split(",") if v.strip()]
        if not sep or not key.strip() or not values:
            raise SweepError(f"--only {item!r}: expected AXIS=V1,V2, e.g. qubits=2,4")
        wanted.setdefault(key.strip(), []).extend(values)
    axes = sorted({a for s in runs for a in s.short_tags} | {"group"})
    for key, values in wanted.items():
        if key not in axes:
            raise SweepError(f"--only {key}: not an axis of {name}; its axes are {', '.join(axes)}")
        labels = list(dict.fromkeys(s.axis_label(key) for s in runs if s.axis_label(key) is not None))
        unknown = [v for v in values if v not in labels]
        if unknown:
            raise SweepError(f"--only {key}={','.join(unknown)}: no run of {name} has it; "
                             f"{key} is one of {', '.join(labels)}")
    kept = [s for s in runs if all(s.axis_label(k) in v for k, v in wanted.items())]
    if not kept:
        raise SweepError(f"--only {' '.join(only)}: no run of {name} matches")
    return kept


def load_sweep(path: str | Path, profile: str, overrides: Mapping[str, Any] | None = None,
               only: Sequence[str] = ()) -> Sweep:
    """Expand sweep file ``path`` under ``profile`` into typed runs, or those ``only`` selects (:func:`select`);
    all validation happens here."""
    p, data = _read(path)
    if "variants" in data:
        return _load_variants(p, data, profile, overrides or {}, only)
    kind_name = _kind_name(p, data)
    requested = dict(overrides or {})
    defaults = expand_dotted(_mapping(data.get("defaults"), f"{p.name}: defaults"))
    groups = _mapping(data.get("groups"), f"{p.name}: groups")
    if not groups:
        raise SweepError(f"{p.name}: groups: at least one group is needed")
    prof_defaults, prof_groups, profile_only = _profile(p, data, groups, profile)
    _nested_overrides(overrides or {})  # every override key checked before any group
    cls = config_class(kind_name)
    runs: list[RunSpec] = []
    on_auto: set[int] = set()  # the runs (by id) with device auto, resolved by study.records.devices when known
    selected = [g for g in groups if profile_only is None or g in profile_only]
    for g in selected:
        where_g, where_p = f"{p.name}: group {g}", f"{p.name}: profiles.{profile}"
        vary, group_set, profile_set = _group_axes(p, g, _mapping(groups[g], where_g),
                                      _mapping(prof_groups.get(g), f"{where_p}.groups.{g}"), where_p)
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


def _load_variants(p: Path, data: dict, profile: str, overrides: Mapping[str, Any], only: Sequence[str]) -> Sweep:
    """A variants file (params/robustness.yaml): each variant reruns a paper study's sweep under the same
    profile with its ``set`` (dotted keys) on top, and ``where`` (selection -> more keys) on the runs a
    selection names, on the runs its ``only`` selects, beside that study's own runs. Every run is tagged
    ``pair`` (the variant) and ``choice`` (``reference`` or ``alternative``); a run that two variants share
    is computed once (study.pipeline.executors)."""
    for key in ("kind", "defaults", "groups"):
        if key in data:
            raise SweepError(f"{p.name}: {key!r} and 'variants' do not go together: a variants file names studies")
    variants = _mapping(data.get("variants"), f"{p.name}: variants")
    profiles = _mapping(data.get("profiles"), f"{p.name}: profiles")
    if profile not in profiles:
        raise SweepError(f"{p.name}: unknown profile {profile!r}; profiles: {', '.join(profiles) or '(none)'}")
    prof = _mapping(profiles[profile], f"{p.name}: profiles.{profile}")
    _check_keys(prof, VARIANT_PROFILE_KEYS, f"{p.name}: profiles.{profile}")
    chosen = prof.get("variants") or list(variants)
    runs: list[RunSpec] = []
    for name in chosen:
        if name not in variants:
            raise SweepError(f"{p.name}: profiles.{profile}.variants: unknown variant {name!r}; "
                             f"variants: {', '.join(variants)}")
        where = f"{p.name}: variants.{name}"
        v = _mapping(variants[name], where)
        _check_keys(v, VARIANT_KEYS, where)
        if not isinstance(v.get("study"), str):
            raise SweepError(f"{where}: study: expected a study's name, got {v.get('study')!r}")
        change = _mapping(v.get("set"), f"{where}: set")
        per_run = {sel: _mapping(extra, f"{where}: where.{sel}")
                   for sel, extra in _mapping(v.get("where"), f"{where}: where").items()}
        if not change and not any(per_run.values()):
            raise SweepError(f"{where}: set: the variant changes nothing")
        for key, kind in (("pool", bool), ("claims", list), ("reread", str)):
            if key in v and not isinstance(v[key], kind):
                raise SweepError(f"{where}: {key}: expected a {kind.__name__}, got {v[key]!r}")
        only_v = list(v.get("only") or ())
        for choice in ("reference", "alternative"):
            base = load_sweep(params_file(v["study"]), profile,
                              {**overrides, **(change if choice == "alternative" else {})}, only_v).runs
            if choice == "alternative":
                base = _changed_where(where, per_run, base)
            runs += [RunSpec(s.kind, s.group, {"pair": name, "choice": choice, **s.tags}, s.config) for s in base]
    kinds = sorted({s.kind for s in runs})
    return Sweep(name=p.stem, kind=kinds[0] if len(kinds) == 1 else ", ".join(kinds),
                 description=str(data.get("description") or ""), profile=profile,
                 runs=tuple(select(runs, only, p.stem) if only else runs),
                 groups=tuple(dict.fromkeys(s.group for s in runs)), path=p, overrides=dict(overrides))


def _changed_where(where: str, per_run: Mapping[str, Mapping], runs: Sequence[RunSpec]) -> list[RunSpec]:
    """``runs`` with each run a ``where`` selection (``AXIS=V``) names changed by that entry's keys, e.g. other
    observables at one qubit count. The change goes to the named runs' configs directly: an override through
    the sweep would reach every value of the axis that varies the key (and is refused for that)."""
    out = list(runs)
    for selection, extra in per_run.items():
        named = {id(s) for s in select(out, [selection], where)}
        try:
            out = [replace(s, config=from_dict(type(s.config), deep_merge(to_dict(s.config), expand_dotted(extra))))
                   if id(s) in named else s for s in out]
        except ConfigError as e:
            raise SweepError(f"{where}: where.{selection}: {e}") from None
    return out


def variants(path: str | Path) -> dict[str, dict]:
    """The variants of a variants file: name -> its ``study``, ``about``, ``set`` and ``only``."""
    p, data = _read(path)
    return {name: dict(_mapping(v, f"{p.name}: variants.{name}")) for name, v in
            _mapping(data.get("variants"), f"{p.name}: variants").items()}


# --------------------------------------------------------------------------- overrides as text

ASSIGNMENT = re.compile(r"\s+(?=[A-Za-z_][\w.]*=)")  # where one "k=v k2=v2" text holds the next assignment
SET_EXAMPLE = '{"lr.variational": 0.01} or "lr.variational=0.01 dqn.batch_size=32"'


MAX_KEY_DEPTH, MAX_VALUE_CHARS = 16, 10_000  # of one --set KEY=VALUE: deeper than any config, longer than any list


def _clipped(text: str, limit: int = 80) -> str:
    """``repr(text)``, cut to ``limit`` characters: an error line never echoes a huge input in full."""
    shown = repr(text)
    return shown if len(shown) <= limit else f"{shown[:limit]}... ({len(text)} characters)"


def parse_assignments(texts: str | Sequence[str], what: str = "--set") -> dict[str, Any]:
    """``"a.b=3 c=[x, y]"`` (or several such texts, as repeated ``--set``) -> ``{"a.b": 3, "c": ["x", "y"]}``,
    values parsed as YAML. A text splits where whitespace precedes ``key=``, so ``SET="k=v k2=v2"`` is
    two overrides and ``c=[x, y]`` stays one."""
    out: dict[str, Any] = {}
    for text in [texts] if isinstance(texts, str) else texts:
        for item in ASSIGNMENT.split(str(text).strip()):
            key, sep, value = item.partition("=")
            key = key.strip()
            if not sep or not key or not re.fullmatch(r"[A-Za-z_][\w.]*", key):
                raise SweepError(f"{what} {_clipped(item)}: expected KEY=VALUE, e.g. agents=3")
            if key.count(".") >= MAX_KEY_DEPTH or len(value) > MAX_VALUE_CHARS:
                raise SweepError(f"{what} {_clipped(key)}: keys go at most {MAX_KEY_DEPTH} levels deep and values "
                                 f"{MAX_VALUE_CHARS} characters long (this one: {key.count('.') + 1} levels, "
                                 f"{len(value)} characters)")
            try:
                out[key] = load_yaml(value) if value.strip() else ""
            except yaml.YAMLError as e:
                raise SweepError(f"{what} {key}={_clipped(value)}: value is not valid YAML ({yaml_error(e)})") from None
    return out


def check_overrides(overrides: Any, what: str = "overrides") -> dict[str, Any]:
    """A notebook's ``overrides``: a mapping of dotted keys, or ``"key=value ..."`` text as ``SET`` takes;
    anything else fails in one line naming the value."""
    if overrides is None:
        return {}
    if isinstance(overrides, str):
        return parse_assignments(overrides, what) if overrides.strip() else {}
    if not isinstance(overrides, Mapping):
        raise SweepError(f"{what} = {overrides!r}: expected a dict of dotted config keys or key=value text, "
                         f"e.g. {SET_EXAMPLE}")
    bad = [k for k in overrides if not isinstance(k, str) or not k]
    if bad:
        raise SweepError(f"{what}: key {bad[0]!r} is not a (dotted) config key name, e.g. {SET_EXAMPLE}")
    return dict(overrides)


def assignment(key: str, value: Any) -> str:
    """``key=value`` with the value in YAML flow style, as ``--set`` reads it back."""
    text = yaml.safe_dump(value, default_flow_style=True, width=10_000).strip()
    return f"{key}={text.removesuffix('...').strip()}"


def describe_overrides(overrides: Mapping[str, Any]) -> str:
    """``lr.variational=0.01, dqn.batch_size=32``, or ``none``."""
    return ", ".join(assignment(k, v) for k, v in overrides.items()) or "none"


def command(sweep: Sweep, action: str = "run", *extra: str) -> str:
    """The ``python -m study`` line that does ``action`` on exactly this sweep: its file, profile and overrides."""
    path = f"params/{sweep.name}.yaml"
    if sweep.path is not None and sweep.path.parent.name != "params":  # a sweep file of the user's own
        rel = os.path.relpath(sweep.path)
        path = str(sweep.path) if rel.startswith("..") else rel
    over = sweep.shown_overrides
    words = ["python", "-m", "study", action, path, "--profile", sweep.profile]
    if "device" in over:
        words += ["--device", str(over.pop("device"))]
    for key, value in over.items():
        words += ["--set", assignment(key, value)]
    return shlex.join([*words, *extra])
