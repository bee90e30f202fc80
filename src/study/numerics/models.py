"""The paper's circuit models (docs/study.md#s1), many agents stacked along a leading dimension.

A :class:`Model` is stateless: it holds the config and turns a parameter dict
(every tensor with a leading agent dimension A) and inputs (A, batch, d) into
Q-values (A, batch, actions). Keeping the parameters outside the model makes
target networks, masked optimiser steps and parameter-shift checks plain
tensor operations. What differs between circuits lives in the family classes
of study.numerics.circuits; the Model adds the observables, the rescaling and w_out.

Parameter names and shapes are each family's own: ``circuits.get(family).groups`` maps the
``variational`` and ``input_scaling`` groups (docs/study.md#s2's learning rates are per group) to
names, and ``shapes()`` gives their shapes; ``Model.groups()`` adds ``output_scaling``: w_out
(A, actions) for every family.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np
import torch

from ..base.config import ConfigError, field, from_dict, require
from . import circuits
from .circuits import fast
from .simulator import DENSE_MAX, Layer, Observables, parse_pauli

GROUPS = ("variational", "input_scaling", "output_scaling")


@dataclass(frozen=True)
class ModelConfig:
    """One circuit model of docs/study.md#s1; the same keys as the ``model:`` block of a params YAML."""

    family: str = field("skolik_reuploading",
                        "circuit family, a name registered in study.numerics.circuits (docs/study.md#s1)")
    n_qubits: int = field(4, "number of qubits n (uqc_single requires 1)")
    n_layers: int = field(5, "number of layers L")
    input_dim: int = field(4, "size d of the (preprocessed) observation or feature vector")
    observables: tuple[str, ...] = field(("Z0Z1", "Z2Z3"), "one Pauli string per action/output, e.g. Z0Z1")
    entanglement: bool = field(True, "CZ ring between layers (docs/study.md#s1); off gives product-state UQC")
    input_scaling: bool = field(True, "train the input scaling (Skolik lambda, UQC w and b)")
    output_scaling: bool = field(True, "train the output weights w_out (else fixed at 1)")
    rescaling: Literal["skolik", "expectation"] = field("skolik", "f(e) = (e+1)/2 (skolik) or e (docs/study.md#s1-4)")
    encoding: Literal["atan", "linear"] = field(
        "atan", "Skolik encoding angle: atan(lam s) (authors' later code) or lam s (their CartPole figures' code); "
        "docs/study.md#s1-2", implicit=True)
    init: Literal["paper", "uniform_2pi"] = field(
        "paper", "paper: docs/study.md#s1-5; uniform_2pi: phi, w, b ~ U[0, 2pi] (docs/study.md#s6)")
    precision: Literal["complex64", "complex128"] = field("complex64", "state-vector precision")

    def __post_init__(self):
        names = circuits.names()
        require(self.family in names, "model.family", self.family, f"must be one of {', '.join(names)}")
        require(isinstance(self.n_qubits, int) and self.n_qubits >= 1, "model.n_qubits", self.n_qubits, "must be >= 1")
        require(isinstance(self.n_layers, int) and self.n_layers >= 1, "model.n_layers", self.n_layers, "must be >= 1")
        require(isinstance(self.input_dim, int) and self.input_dim >= 1, "model.input_dim", self.input_dim,
                "must be >= 1")
        require(self.rescaling in ("skolik", "expectation"), "model.rescaling", self.rescaling,
                "must be 'skolik' or 'expectation'")
        require(self.init in ("paper", "uniform_2pi"), "model.init", self.init, "must be 'paper' or 'uniform_2pi'")
        forms = circuits.get(self.family).angle_forms
        require(self.encoding in forms, "model.encoding", self.encoding,
                f"{self.family} computes {' or '.join(repr(e) for e in forms)}")
        require(len(self.observables) >= 1, "model.observables", self.observables, "list at least one Pauli string")
        for obs in self.observables:
            try:
                parse_pauli(obs, self.n_qubits)
            except ValueError as e:
                raise ConfigError(f"model.observables={obs!r}: {e}") from None
        circuits.get(self.family).check(self)

    @property
    def n_actions(self) -> int:
        return len(self.observables)


class Model:
    """A stack of independent agents of one circuit model (docs/study.md#s1): a family plus observables,
    rescaling and output weights."""

    def __init__(self, config: ModelConfig, entangled: Sequence[bool] | None = None, arithmetic: str = "exact"):
        """``entangled``: per agent, whether its CZ ring is on (packed stacks); None: ``config.entanglement``.
        ``arithmetic``: ``exact`` (the reference bits) or ``fast`` (study.numerics.circuits.fast)."""
        fast.require_arithmetic("arithmetic", arithmetic)
        if arithmetic == "fast":
            fast.check(config)
        self.config, self.arithmetic = config, arithmetic
        self.family = circuits.get(config.family)(config, entangled)
        self.n = config.n_qubits
        self.L = config.n_layers
        self.observables = Observables(config.observables, config.n_qubits)
        self.cdtype = self.family.cdtype
        self.dtype = self.family.dtype
        # With C = 1, s' runs in a forward of its own, without gradient (study.numerics.gradients.td_loss): in the
        # fast arithmetic above DENSE_MAX qubits, where the backward over the state outweighs a second call.
        self.target_apart = arithmetic == "fast" and config.n_qubits > DENSE_MAX

    def rows(self, idx) -> Model:
        """The model of agents ``idx`` of this stack: itself unless its agents differ in entanglement."""
        mask = self.family.entangled
        if mask is None or (len(idx) == len(mask) and (np.asarray(idx) == np.arange(len(mask))).all()):
            return self  # all agents, in order
        sub, sub.family = copy.copy(self), copy.copy(self.family)
        sub.family.entangled = self.family.entangled[torch.as_tensor(idx, device=self.family.entangled.device)]
        return sub

    # ------------------------------------------------------------------ parameters

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-agent shape of every parameter tensor."""
        return {**self.family.shapes(), "w_out": (self.config.n_actions,)}

    def groups(self) -> dict[str, tuple[str, ...]]:
        """Parameter names of each optimiser group (docs/study.md#s2)."""
        return {**self.family.groups, "output_scaling": ("w_out",)}

    def trainable_groups(self) -> tuple[str, ...]:
        """The groups an optimiser updates; the others stay at their initial values."""
        c = self.config
        flags = {"variational": True, "input_scaling": c.input_scaling, "output_scaling": c.output_scaling}
        return tuple(g for g in GROUPS if flags[g])

    def init_params(self, seeds: Sequence[int], device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
        """Initial parameters of len(seeds) agents, agent k drawn from its own generator seeds[k]."""
        per_agent = [self._init_one(int(s)) for s in seeds]
        return {k: torch.stack([p[k] for p in per_agent]).to(device) for k in per_agent[0]}

    def _init_one(self, seed: int) -> dict[str, torch.Tensor]:
        p = self.family.init(torch.Generator().manual_seed(seed))
        p["w_out"] = torch.ones(self.config.n_actions, dtype=self.dtype)  # w_out = 1 (docs/study.md#s1-5)
        return p

    # ------------------------------------------------------------------ circuit

    def _inputs(self, x: torch.Tensor) -> torch.Tensor:
        d = self.config.input_dim
        if x.dim() != 3 or x.shape[-1] != d:
            raise ValueError(f"inputs must have shape (agents, batch, {d}), got {tuple(x.shape)}")
        return x.to(self.dtype)

    def circuit(self, params: dict[str, torch.Tensor], x: torch.Tensor) -> list[Layer]:
        """The family's gate layers for inputs x (A, B, d); per-agent angles broadcast as (A, 1, n)."""
        return self.family.gates(params, self._inputs(x))

    def layers(self, params: dict[str, torch.Tensor]) -> dict[str, torch.Tensor] | None:
        """The circuit's tensors of the parameters alone (the family's layer matrices), for several forwards of the
        same parameters (``layers`` below); None where the family shares none."""
        return fast.layers(self.family, params) if self.arithmetic == "fast" else self.family.layers(params)

    def state(self, params: dict[str, torch.Tensor], x: torch.Tensor, layers: dict | None = None) -> torch.Tensor:
        """Final states (A, B, 2^n): the family's fast path where it has one, else its gate list evolved."""
        return self.family.state(params, self._inputs(x), layers)

    # ------------------------------------------------------------------ outputs

    def expectations(self, params: dict[str, torch.Tensor], x: torch.Tensor,
                     layers: dict | None = None) -> torch.Tensor:
        """<O_a> for every agent, input and observable: (A, B, actions)."""
        if self.arithmetic == "fast":
            return fast.expectations(self.family, self.observables, params, self._inputs(x), layers)
        return self.observables.expectations(self.state(params, x, layers))

    def rescale(self, params: dict[str, torch.Tensor], e: torch.Tensor) -> torch.Tensor:
        """Q = w_out * f(e), f of docs/study.md#s1-4."""
        f = (e + 1) / 2 if self.config.rescaling == "skolik" else e
        return params["w_out"][:, None, :] * f

    def __call__(self, params: dict[str, torch.Tensor], x: torch.Tensor, layers: dict | None = None) -> torch.Tensor:
        """Q-values (A, B, actions) of inputs x (A, B, d); ``layers``: :meth:`layers` of ``params``, computed once."""
        return self.rescale(params, self.expectations(params, x, layers))


def build_model(config: ModelConfig | dict, arithmetic: str = "exact") -> Model:
    """Build a :class:`Model` from a ModelConfig or the ``model:`` dict of a params YAML, in ``arithmetic``."""
    if isinstance(config, dict):
        config = from_dict(ModelConfig, config, "model")
    return Model(config, arithmetic=arithmetic)
