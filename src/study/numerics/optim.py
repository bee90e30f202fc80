"""Adam with AMSGrad for a stack of agents, one learning rate per parameter group (docs/study.md#s2).

Equivalent, agent by agent, to ``torch.optim.Adam(amsgrad=True)`` with one
param group per trainable group, but: every state tensor carries the leading
agent dimension, each agent has its own step count, and a boolean mask says
which agents step. A masked-out agent changes neither its parameters nor any
optimiser state (an agent that has solved is frozen, docs/study.md#s4). Groups that are
not trainable get no state and never change.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import torch

from ..base.config import field, require
from .models import GROUPS


@dataclass(frozen=True)
class LearningRates:
    """AMSGrad learning rate of each parameter group (docs/study.md#s2)."""

    variational: float = field(0.001, "theta (Skolik) or phi (UQC)")
    input_scaling: float = field(0.001, "lambda (Skolik) or w, b (UQC)")
    output_scaling: float = field(0.1, "w_out")

    def __post_init__(self):
        for g in GROUPS:
            require(getattr(self, g) > 0, f"lr.{g}", getattr(self, g), "must be positive")


def param_learning_rates(model, rates: LearningRates) -> dict[str, float]:
    """Learning rate of every parameter of the model's trainable groups (fixed groups get none)."""
    return {name: getattr(rates, g) for g in model.trainable_groups() for name in model.groups()[g]}


class StackedAMSGrad:
    """Masked, per-agent AMSGrad over a dict of (A, ...) parameter tensors."""

    def __init__(
        self,
        params: Mapping[str, torch.Tensor],
        lrs: Mapping[str, float],
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ):
        """lrs maps each trainable parameter name to its learning rate; other names stay fixed."""
        self.lrs = dict(lrs)
        self.beta1, self.beta2 = betas
        self.eps = eps
        any_p = next(iter(params.values()))
        self.steps = torch.zeros(any_p.shape[0], dtype=torch.float64, device=any_p.device)
        self.state = {
            k: {
                "m": torch.zeros_like(params[k]),
                "v": torch.zeros_like(params[k]),
                "vmax": torch.zeros_like(params[k]),
            }
            for k in self.lrs
        }

    @torch.no_grad()
    def step(self, params: dict[str, torch.Tensor], grads: Mapping[str, torch.Tensor], mask: torch.Tensor) -> None:
        """Update params in place for the agents where mask (A,) is True."""
        if not bool(mask.any()):
            return
        self.steps = torch.where(mask, self.steps + 1, self.steps)
        # The bias corrections come from Python's pow, one agent at a time: a vectorised torch.pow rounds
        # differently in the lanes of a SIMD register than in the tail, so an agent's value would depend on
        # its position in the stack (docs/study.md#s4-layout). 1/bc1 * lr is what torch computes for lr / bc1
        # with lr a number; with lr one value per agent (a pack) it is computed the same way.
        t = self.steps.clamp(min=1).tolist()
        bc1 = torch.tensor([1 - self.beta1**s for s in t], dtype=torch.float64, device=self.steps.device)
        bc2_sqrt = torch.tensor([1 - self.beta2**s for s in t], dtype=torch.float64, device=self.steps.device).sqrt()
        for k, lr in self.lrs.items():
            p, g, s = params[k], grads[k], self.state[k]
            shape = (-1,) + (1,) * (p.dim() - 1)
            sel = mask.view(shape)
            m = torch.where(sel, s["m"] + (g - s["m"]) * (1 - self.beta1), s["m"])
            v = torch.where(sel, s["v"] * self.beta2 + (1 - self.beta2) * g * g, s["v"])
            vmax = torch.where(sel, torch.maximum(s["vmax"], v), s["vmax"])
            step_size = (bc1.reciprocal() * lr).to(p.dtype).view(shape)
            denom = vmax.sqrt() / bc2_sqrt.to(p.dtype).view(shape) + self.eps
            p.copy_(torch.where(sel, p - step_size * m / denom, p))
            s["m"], s["v"], s["vmax"] = m, v, vmax
