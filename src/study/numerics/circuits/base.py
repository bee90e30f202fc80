"""The interface every circuit family implements (docs/study.md#s1), and its reference state engine.

A family owns everything that differs between circuits: its parameter groups and shapes, their
initialisation, its config checks, its part of the observation preprocessing, and its gate list.
:meth:`CircuitFamily.state` evolves that gate list with study.numerics.simulator; a family may override it
with a hand-derived fast path, which tests/numerics/test_circuits.py checks against this default.
"""
from __future__ import annotations

from typing import Any, ClassVar, Mapping, Sequence

import numpy as np
import torch

from .. import simulator as sim
from ..simulator import Layer

Params = Mapping[str, torch.Tensor]


class CircuitFamily:
    """One circuit family for a given model config; parameters carry a leading agent dimension A."""

    name: ClassVar[str]
    label: ClassVar[str | None] = None  # the paper's name, used in figure legends (default: the id)
    # Parameter names of the family's optimiser groups (docs/study.md#s2); w_out (output_scaling) is the Model's.
    groups: ClassVar[dict[str, tuple[str, ...]]]
    # The ModelConfig switches the study varies for this family (named when a run is described).
    switches: ClassVar[tuple[str, ...]] = ()
    # The model.encoding values the family computes (docs/study.md#s1-2); the first is the default's.
    angle_forms: ClassVar[tuple[str, ...]] = ("atan",)

    def __init__(self, config: Any, entangled: Sequence[bool] | None = None):
        """``entangled``: per agent (A,), whether its CZ ring is on (a packed stack, see :meth:`agent_switches`);
        it needs ``config.entanglement`` (the ring) and a samples-last fast path. None: every agent follows
        ``config.entanglement``."""
        self.config = config
        self.n, self.L, self.d = config.n_qubits, config.n_layers, config.input_dim
        self.cdtype = getattr(torch, config.precision)
        self.dtype = torch.float32 if config.precision == "complex64" else torch.float64
        if entangled is not None and "entanglement" not in self.agent_switches(config):
            raise ValueError(f"{self.name} with n_qubits={self.n} cannot switch entanglement per agent")
        if entangled is not None and not config.entanglement:
            raise ValueError("a per-agent entanglement mask needs config.entanglement (the ring it switches)")
        self.entangled = None if entangled is None else torch.as_tensor(np.asarray(entangled, dtype=bool))

    @classmethod
    def agent_switches(cls, config: Any) -> tuple[str, ...]:
        """The ModelConfig switches that may differ between the agents of one packed stack: none."""
        return ()

    @classmethod
    def check(cls, config: Any) -> None:
        """Family-specific config checks (raise ConfigError naming the field); none by default."""

    @classmethod
    def observe(cls, features: np.ndarray, env: Any) -> np.ndarray:
        """The family's part of the observation preprocessing (docs/study.md#s3), after the environment's."""
        return features

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-agent shape of every circuit parameter."""
        raise NotImplementedError

    def init(self, g: torch.Generator) -> dict[str, torch.Tensor]:
        """Initial circuit parameters of one agent, drawn from generator g (docs/study.md#s1)."""
        raise NotImplementedError

    def gates(self, params: Params, x: torch.Tensor) -> list[Layer]:
        """The gate layers for inputs x (A, B, d); per-agent angles broadcast as (A, 1, n)."""
        raise NotImplementedError

    def layers(self, params: Params) -> dict[str, torch.Tensor] | None:
        """The family's tensors that depend on the parameters only (the layer matrices of its fast path), each with
        the leading agent axis, or None (the reference engine shares nothing). Every forward of the same parameters
        may take them from one call, :meth:`state`'s ``layers`` (the DQN tick: the action forward and the update)."""
        return None

    def state(self, params: Params, x: torch.Tensor, layers: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
        """Final states (A, B, 2^n): the reference engine, the gate list evolved by study.numerics.simulator.
        ``layers``: :meth:`layers` of these parameters, computed once for several forwards (None: computed here)."""
        psi = sim.evolve(self.n, self.gates(params, x), self.cdtype, x.device)
        return psi.expand(*x.shape[:2], psi.shape[-1])

    def samples_last(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Inputs (A, d, B) and the CZ-ring diagonal for samples-last fast paths: (2^n,), or (A, 2^n) with
        ones for the agents whose ring is off (per-agent entanglement), or None without entanglement."""
        cz = sim.constant("cz", self.n, self.dtype, x.device) if self.config.entanglement else None
        if cz is not None and self.entangled is not None:
            if len(self.entangled) != x.shape[0]:
                raise ValueError(f"entanglement mask for {len(self.entangled)} agents, inputs for {x.shape[0]}")
            self.entangled = self.entangled.to(x.device)  # once: a no-op after the first call
            cz = torch.where(self.entangled[:, None], cz, torch.ones_like(cz))  # ones: those agents skip the ring
        return x.transpose(-1, -2), cz


def has_fast_path(cls: type[CircuitFamily]) -> bool:
    """Whether a family overrides the reference state engine."""
    return cls.state is not CircuitFamily.state
