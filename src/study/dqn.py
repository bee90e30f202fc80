"""Deep Q-learning for a stack of VQC agents trained in lockstep (SPEC S4)."""
from __future__ import annotations

import torch

from .models import Model


def td_loss(
    model: Model,
    online: dict[str, torch.Tensor],
    target: dict[str, torch.Tensor],
    batch: tuple[torch.Tensor, ...],
    gamma: float,
) -> torch.Tensor:
    """Per-agent MSE between y = r + gamma max_a' Q_target(s', a') (1 - done) and Q_online(s, a): (A,).

    batch = (s (A,B,d), a (A,B) long, r (A,B), s' (A,B,d), done (A,B) float).
    Agents' losses are independent, so the gradient of their sum is each agent's own gradient.
    """
    s, a, r, s2, done = batch
    with torch.no_grad():
        y = r + gamma * model(target, s2).max(dim=-1).values * (1 - done)
    q = model(online, s).gather(-1, a[..., None]).squeeze(-1)
    return ((y - q) ** 2).mean(dim=-1)


def loss_and_grads(
    model: Model,
    online: dict[str, torch.Tensor],
    target: dict[str, torch.Tensor],
    batch: tuple[torch.Tensor, ...],
    gamma: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Per-agent loss (A,) and the gradient of every parameter (fixed groups included, SPEC S4)."""
    leaves = {k: v.detach().requires_grad_(True) for k, v in online.items()}
    loss = td_loss(model, leaves, target, batch, gamma)
    grads = torch.autograd.grad(loss.sum(), list(leaves.values()))
    return loss.detach(), dict(zip(leaves, grads))


def grad_norms(model: Model, grads: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Per-agent L2 norms (A,): ``total`` over all parameters, and one per group."""
    sq = {k: g.flatten(1).pow(2).sum(1) for k, g in grads.items()}
    out = {group: sum(sq[k] for k in names).sqrt() for group, names in model.groups().items()}
    out["total"] = sum(sq.values()).sqrt()
    return out
