"""Typed configs: frozen dataclasses built from plain dicts (YAML) that reject unknown keys.

Every config class documents each field with a one-line string in its
``metadata["doc"]`` (use :func:`field`). :func:`from_dict` checks keys and
types and names the offending ``path.key`` and value in its error, so bad input
fails before any compute starts.
"""
from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from typing import Any, Literal, TypeVar, get_args, get_origin

import numpy as np

T = TypeVar("T")


class ConfigError(ValueError):
    """A config value is missing, unknown or of the wrong type or range."""


def field(default: Any = dataclasses.MISSING, doc: str = "", implicit: bool = False, **kw) -> Any:
    """A dataclass field with a one-line doc (shown in errors and `python -m study plan`).

    ``implicit``: a field added after runs were keyed; :func:`to_dict` leaves it out while it holds its
    default, so every run keyed before it keeps its hash (docs/store.md#identity).
    """
    meta = {"doc": doc, "implicit": implicit}
    if isinstance(default, (list, dict, set)):
        kw["default_factory"] = lambda d=default: type(d)(d)
        return dataclasses.field(metadata=meta, **kw)
    return dataclasses.field(default=default, metadata=meta, **kw)


def _union(value: Any, tp: Any, path: str) -> Any:
    errors = []
    for arg in get_args(tp):
        if arg is type(None):
            if value is None:
                return None
            continue
        try:
            return _check(value, arg, path)
        except ConfigError as e:
            errors.append(str(e))
    raise ConfigError(errors[0] if len(errors) == 1 else f"{path}: {value!r} matches none of {tp}")


def _scalar(value: Any, tp: Any, path: str) -> Any:
    """bool, int, float (finite) and str; any other annotation passes the value through."""
    if tp is bool and not isinstance(value, bool):
        raise ConfigError(f"{path}: expected true or false, got {value!r}")
    if tp is int and isinstance(value, float) and value.is_integer():
        value = int(value)  # 1e6 in YAML is a float; an integral one is the integer it names
    if tp is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise ConfigError(f"{path}: expected an integer, got {value!r}")
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{path}={value!r}: every number in a config must be finite")
        return float(value)
    if tp is str and not isinstance(value, str):
        raise ConfigError(f"{path}: expected a string, got {value!r}")
    return value


def _check(value: Any, tp: Any, path: str) -> Any:
    """Coerce/validate one value against a type annotation; raise ConfigError naming path."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp):
        if dataclasses.is_dataclass(value) and isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping, got {value!r}")
        return from_dict(tp, value, path)
    if origin is Literal:
        if value not in get_args(tp):
            choices = ", ".join(repr(a) for a in get_args(tp))
            raise ConfigError(f"{path}: {value!r} is not one of {choices}")
        return value
    if origin in (typing.Union, types.UnionType):
        return _union(value, tp, path)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {value!r}")
        args = get_args(tp)
        item = args[0] if args else Any
        return tuple(_check(v, item, f"{path}[{i}]") for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping, got {value!r}")
        _, vt = get_args(tp) or (Any, Any)
        return {k: _check(v, vt, f"{path}.{k}") for k, v in value.items()}
    return _scalar(value, tp, path)


def from_dict(cls: type[T], data: dict, path: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys and bad types raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path or cls.__name__}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in data if k not in fields]
    if unknown:
        where = f"{path}." if path else ""
        raise ConfigError(
            f"unknown key {where}{unknown[0]} (value {data[unknown[0]]!r}); "
            f"known keys: {', '.join(fields)}"
        )
    kwargs = {}
    for name, f in fields.items():
        key = f"{path}.{name}" if path else name
        if name in data:
            kwargs[name] = _check(data[name], hints[name], key)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"missing key {key}: {f.metadata.get('doc', '')}")
    try:
        return cls(**kwargs)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}" if path and not str(e).startswith(path) else str(e)) from None


def to_dict(cfg: Any) -> Any:
    """Plain (JSON/YAML-ready) form of a config: dataclasses to dicts, tuples to lists; an implicit field
    at its default is left out (see :func:`field`)."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)
                if not (f.metadata.get("implicit") and getattr(cfg, f.name) == f.default)}
    if isinstance(cfg, (list, tuple)):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {k: to_dict(v) for k, v in cfg.items()}
    return cfg


def require(condition: bool, key: str, value: Any, why: str) -> None:
    """Raise ConfigError ``key=value: why`` unless condition holds (for __post_init__ checks)."""
    if not condition:
        raise ConfigError(f"{key}={value!r}: {why}")


def env_seconds(name: str, default: float, what: str) -> float:
    """Seconds from environment variable ``name`` (``default`` where unset): a number > 0 (inf: never),
    else a ConfigError naming the variable, its value and what it sets."""
    text = os.environ.get(name)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0:  # NaN fails too
        raise ConfigError(f"{name}={text!r}: expected a number of seconds > 0 ({what})")
    return value


def require_device(key: str, device: str) -> None:
    """A torch device name: cpu, cuda or cuda:N (mps where torch has it)."""
    require(isinstance(device, str) and device.split(":")[0] in ("cpu", "cuda", "mps"), key, device,
            "must be a torch device such as 'cpu' or 'cuda' (or 'auto' in a sweep: the faster, per run)")


def require_even_qubits(key: str, qubits, why: str) -> None:
    """A non-empty list of distinct even qubit counts >= 2 (the two-half observables need even n)."""
    require(len(qubits) >= 1, key, qubits, "list at least one number of qubits")
    for n in qubits:
        require(isinstance(n, int) and n >= 2 and n % 2 == 0, key, qubits,
                f"every n must be an even integer >= 2 ({why})")
    require(len(set(qubits)) == len(qubits), key, qubits, "lists an n twice")


def seed_sequence(seed: int, *key: int):
    """The one seed derivation of the package: numpy's SeedSequence of (seed, *key), independent across keys."""
    return np.random.SeedSequence([seed, *key])


def derive_seed(seed: int, *key: int) -> int:
    """A 32-bit seed for one (purpose, ...) key of a master seed."""
    return int(seed_sequence(seed, *key).generate_state(1)[0])
