"""The variants format (params/robustness.yaml, docs/study.md#s11): each variant reruns a paper study's sweep
under the same profile with a change on top, beside that study's own runs.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from ..base.config import ConfigError, from_dict, to_dict
from ..base.paths import params_file
from .overrides import deep_merge, expand_dotted
from .specs import RunSpec, Sweep, select
from .sweep_file import SweepError, check_keys, mapping, read_params

VARIANT_KEYS = ("study", "about", "set", "where", "only", "pool", "claims", "reread")  # docs/study.md#s11
VARIANT_PROFILE_KEYS = ("description", "variants")


def load_variants(p: Path, data: dict, profile: str, overrides: Mapping[str, Any], only: Sequence[str],
                  load: Callable[..., Sweep]) -> Sweep:
    """A variants file (params/robustness.yaml): each variant reruns a paper study's sweep under the same
    profile with its ``set`` (dotted keys) on top, and ``where`` (selection -> more keys) on the runs a
    selection names, on the runs its ``only`` selects, beside that study's own runs. Every run is tagged
    ``pair`` (the variant) and ``choice`` (``reference`` or ``alternative``); a run that two variants share
    is computed once (study.pipeline.executors)."""
    for key in ("kind", "defaults", "groups"):
        if key in data:
            raise SweepError(f"{p.name}: {key!r} and 'variants' do not go together: a variants file names studies")
    variants = mapping(data.get("variants"), f"{p.name}: variants")
    profiles = mapping(data.get("profiles"), f"{p.name}: profiles")
    if profile not in profiles:
        raise SweepError(f"{p.name}: unknown profile {profile!r}; profiles: {', '.join(profiles) or '(none)'}")
    prof = mapping(profiles[profile], f"{p.name}: profiles.{profile}")
    check_keys(prof, VARIANT_PROFILE_KEYS, f"{p.name}: profiles.{profile}")
    chosen = prof.get("variants") or list(variants)
    runs: list[RunSpec] = []
    for name in chosen:
        if name not in variants:
            raise SweepError(f"{p.name}: profiles.{profile}.variants: unknown variant {name!r}; "
                             f"variants: {', '.join(variants)}")
        where = f"{p.name}: variants.{name}"
        v = mapping(variants[name], where)
        check_keys(v, VARIANT_KEYS, where)
        if not isinstance(v.get("study"), str):
            raise SweepError(f"{where}: study: expected a study's name, got {v.get('study')!r}")
        change = mapping(v.get("set"), f"{where}: set")
        per_run = {sel: mapping(extra, f"{where}: where.{sel}")
                   for sel, extra in mapping(v.get("where"), f"{where}: where").items()}
        if not change and not any(per_run.values()):
            raise SweepError(f"{where}: set: the variant changes nothing")
        for key, kind in (("pool", bool), ("claims", list), ("reread", str)):
            if key in v and not isinstance(v[key], kind):
                raise SweepError(f"{where}: {key}: expected a {kind.__name__}, got {v[key]!r}")
        only_v = list(v.get("only") or ())
        for choice in ("reference", "alternative"):
            base = load(params_file(v["study"]), profile,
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
    p, data = read_params(path)
    return {name: dict(mapping(v, f"{p.name}: variants.{name}")) for name, v in
            mapping(data.get("variants"), f"{p.name}: variants").items()}
