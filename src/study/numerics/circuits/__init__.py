"""Circuit families (docs/study.md#s1), one class each, registered by name.

A family is a :class:`CircuitFamily` subclass decorated with :func:`register`; study.numerics.models wraps
any registered family with observables, rescaling and agent stacking.
"""
from __future__ import annotations

from . import skolik, uqc  # noqa: F401  (importing a family module registers its classes)
from .base import CircuitFamily, has_fast_path
from .registry import REGISTRY, get, names, register

__all__ = ["REGISTRY", "CircuitFamily", "get", "half_z_observables", "has_fast_path", "names", "register"]


def half_z_observables(n: int) -> tuple[str, str]:
    """Two half Z products, Z_0..Z_{n/2-1} and Z_{n/2}..Z_{n-1} (docs/study.md#s6, #s7)."""
    h = n // 2
    return "".join(f"Z{q}" for q in range(h)), "".join(f"Z{q}" for q in range(h, n))
