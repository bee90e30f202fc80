"""The registry of circuit families: name -> class (docs/study.md#s1)."""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # for the annotations only: base imports the simulator, the registry needs nothing
    from .base import CircuitFamily

REGISTRY: dict[str, type[CircuitFamily]] = {}


def register(cls: type[CircuitFamily]) -> type[CircuitFamily]:
    """Class decorator: make a family available under its ``name`` (model.family in a params YAML)."""
    REGISTRY[cls.name] = cls
    return cls


def names() -> tuple[str, ...]:
    """Every registered family name, in registration order."""
    return tuple(REGISTRY)


def get(name: str) -> type[CircuitFamily]:
    """The family class registered under name; KeyError naming the choices otherwise."""
    if name not in REGISTRY:
        raise KeyError(f"unknown circuit family {name!r}; choose one of {', '.join(REGISTRY)}")
    return REGISTRY[name]
