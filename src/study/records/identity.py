"""A run's identity: its kind and resolved config, as canonical JSON and as the hash that keys it.

The store keys its folders by :func:`config_hash`; digests, checkpoints and packs name their files
by it, so a run is the same run wherever it is looked up.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any, Mapping

from ..base.config import ConfigError, from_dict, to_dict
from .kinds import config_class

HASH_CHARS = 16


def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no whitespace): the text that is hashed."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def resolve_config(kind: str, config: Any) -> Any:
    """The typed config of ``kind``: dicts go through from_dict, dataclasses are re-normalised.

    Re-normalising makes ``Cfg(lr=1)`` and ``Cfg(lr=1.0)`` the same run.
    """
    if isinstance(config, Mapping):
        return from_dict(config_class(kind), dict(config))
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return from_dict(type(config), to_dict(config))
    raise ConfigError(f"config of kind {kind!r}: expected a mapping or a config dataclass, got {config!r}")


def plain_hash(kind: str, plain: Any) -> str:
    """First 16 hex chars of sha256 over the canonical JSON of {kind, config as a plain dict}."""
    return hashlib.sha256(canonical_json({"kind": kind, "config": plain}).encode()).hexdigest()[:HASH_CHARS]


def config_hash(kind: str, config: Any) -> str:
    """The key of a run: :func:`plain_hash` of its resolved config."""
    return plain_hash(kind, to_dict(resolve_config(kind, config)))
