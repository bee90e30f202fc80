"""A params file read as data: the path of a sweep file, the hardened YAML loader (YAML 1.2 floats, no key given
twice, bounded aliases and size), and the checks on its keys.
Expanding it into runs is :mod:`study.pipeline.sweep`'s job.
"""
from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path
from typing import Any, Mapping

import yaml

from ..base.config import ConfigError
from ..base.paths import project_root
from ..records.preflight import fmt_bytes

TOP_KEYS = ("kind", "description", "defaults", "groups", "profiles", "variants")


class SweepError(ConfigError):
    """A sweep file, profile or override is malformed (subclass of ConfigError)."""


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


def read_params(path: str | Path) -> tuple[Path, dict]:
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
    check_keys(data, TOP_KEYS, f"{p.name}")
    return p, data


def yaml_error(e: yaml.YAMLError) -> str:
    """One line with the line and column of a YAML syntax error."""
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    what = " ".join(str(getattr(e, "problem", None) or e).split())
    return f"line {mark.line + 1} column {mark.column + 1}: {what}" if mark is not None else what


def check_keys(d: Mapping, allowed: tuple[str, ...], where: str) -> None:
    for k in d:
        if k not in allowed:
            raise SweepError(f"{where}: unknown key {k!r} (value {d[k]!r}); known keys: {', '.join(allowed)}")


def mapping(value: Any, where: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise SweepError(f"{where}: expected a mapping, got {value!r}")
    return value


def sweep_profiles(path: str | Path) -> list[str]:
    """The profile names of a sweep file, in file order."""
    p, data = read_params(path)
    return list(mapping(data.get("profiles"), f"{p.name}: profiles"))
