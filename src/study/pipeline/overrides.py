"""Overrides: dotted config keys merged into nested mappings, and the ``KEY=VALUE`` text of ``--set`` and of a
notebook's ``overrides``, parsed, checked and written back.
"""
from __future__ import annotations

import copy
import re
from typing import Any, Mapping, Sequence

import yaml

from .sweep_file import SweepError, load_yaml, yaml_error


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


def nested_overrides(overrides: Mapping[str, Any], skip: tuple[str, ...] = ()) -> dict:
    """Dotted overrides as one nested mapping, None values and ``skip`` keys left out."""
    over: dict = {}
    for k, v in overrides.items():
        if v is None or k in skip:
            continue
        if not isinstance(k, str):
            raise SweepError(f"override {k!r}: expected a (dotted) key name")
        over = deep_merge(over, dotted(k, expand_dotted(v)))
    return over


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
