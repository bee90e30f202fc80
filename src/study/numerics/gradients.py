"""The TD loss of a stack of agents and its per-agent gradients and gradient norms.

Shared by the DQN trainer (docs/study.md#s4), the barren-plateau kind (gradients
at initialisation) and the supervised kind (gradient norms per step).
"""
from __future__ import annotations

import torch

from .models import Model

Params = dict[str, torch.Tensor]
"""A stack's parameters (or their gradients) by name, each with a leading agent axis."""
Batch = tuple[torch.Tensor, ...]
"""(s, a, r, s', done), each with leading (agents, batch) axes."""
Gamma = float | torch.Tensor
"""A discount factor: one number, or one per agent (A, 1)."""


def td_loss(model: Model, online: Params, target: Params | None, batch: Batch, gamma: Gamma,
            layers: dict | None = None) -> torch.Tensor:
    """Per-agent MSE between y = r + gamma max_a' Q_target(s', a') (1 - done) and Q_online(s, a): (A,).

    batch = (s (A,B,d), a (A,B) long, r (A,B), s' (A,B,d), done (A,B) float). ``target=None``
    means the target network equals the online one (C = 1): then s and s' go through a single
    forward of 2B samples, and y is detached (where ``model.target_apart``, two forwards, s' without gradient, so
    that the hand-written backward covers B samples instead of 2B). Agents' losses are independent, so the gradient of
    their sum is each agent's own gradient. ``gamma`` is a number or one value per agent (A, 1). ``layers``:
    ``model.layers(online)``, computed once for several forwards (None: computed here).
    """
    s, a, r, s2, done = batch
    if target is None and model.target_apart:  # s' apart, without gradient: the backward covers s alone
        with torch.no_grad():
            q_next = model(online, s2, layers)
        q_all = model(online, s, layers)
    elif target is None:
        both = model(online, torch.cat([s, s2], dim=1), layers)
        q_all, q_next = both[:, : s.shape[1]], both[:, s.shape[1] :].detach()
    else:
        with torch.no_grad():
            q_next = model(target, s2)
        q_all = model(online, s, layers)
    y = r + gamma * q_next.max(dim=-1).values * (1 - done)
    q = q_all.gather(-1, a[..., None]).squeeze(-1)
    return ((y - q) ** 2).mean(dim=-1)


def loss_and_grads(model: Model, online: Params, target: Params | None, batch: Batch,
                   gamma: Gamma) -> tuple[torch.Tensor, Params]:
    """Per-agent loss (A,) and the gradient of every parameter (fixed groups included, docs/study.md#s4)."""
    leaves = {k: v.detach().requires_grad_(True) for k, v in online.items()}
    loss = td_loss(model, leaves, target, batch, gamma)
    grads = torch.autograd.grad(loss.sum(), list(leaves.values()))
    return loss.detach(), dict(zip(leaves, grads, strict=True))


def grad_norms(model: Model, grads: Params) -> Params:
    """Per-agent L2 norms (A,): ``total`` over all parameters, and one per group."""
    sq = {k: g.flatten(1).pow(2).sum(1) for k, g in grads.items()}
    out = {group: sum(sq[k] for k in names).sqrt() for group, names in model.groups().items()}
    out["total"] = sum(sq.values()).sqrt()
    return out
