"""The replay memory of a stack of DQN agents (docs/study.md#s4): one FIFO buffer of ``capacity`` transitions
(s, a, r, s', done) per agent, held as (agents, capacity, ...) tensors so that a stack adds and samples for every
agent at once. The one-agent reference (:mod:`study.trainers.reference_dqn`) keeps its own list-based buffer.
"""
from __future__ import annotations

import numpy as np
import torch


class StackedReplay:
    """One FIFO replay buffer per agent, stored as (A, capacity, ...) tensors."""

    FIELDS = ("s", "s2", "a", "r", "done", "size", "ptr")

    def __init__(self, agents: int, capacity: int, features: int, dtype: torch.dtype, device):
        self.capacity = capacity
        self.s = torch.zeros(agents, capacity, features, dtype=dtype, device=device)
        self.s2 = torch.zeros_like(self.s)
        self.a = torch.zeros(agents, capacity, dtype=torch.long, device=device)
        self.r = torch.zeros(agents, capacity, dtype=dtype, device=device)
        self.done = torch.zeros(agents, capacity, dtype=dtype, device=device)
        self.size = np.zeros(agents, dtype=np.int64)
        self.ptr = np.zeros(agents, dtype=np.int64)

    def add(self, idx: np.ndarray, s, a, r, s2, done) -> None:
        """Store one transition for each agent in idx (tensors of leading size len(idx))."""
        rows = torch.as_tensor(idx, device=self.s.device)
        cols = torch.as_tensor(self.ptr[idx], device=self.s.device)
        self.s[rows, cols] = s
        self.a[rows, cols] = a
        self.r[rows, cols] = r
        self.s2[rows, cols] = s2
        self.done[rows, cols] = done
        self.ptr[idx] = (self.ptr[idx] + 1) % self.capacity
        self.size[idx] = np.minimum(self.size[idx] + 1, self.capacity)

    def sample(self, idx: np.ndarray, positions: np.ndarray) -> tuple[torch.Tensor, ...]:
        """The transitions at positions (len(idx), B) of the agents idx."""
        rows = torch.as_tensor(idx, device=self.s.device)[:, None]
        cols = torch.as_tensor(positions, device=self.s.device)
        return self.s[rows, cols], self.a[rows, cols], self.r[rows, cols], self.s2[rows, cols], self.done[rows, cols]

    def state_dict(self) -> dict:
        """The buffers and their fill state, for a checkpoint."""
        return {k: getattr(self, k) for k in self.FIELDS}

    def load_state_dict(self, state: dict) -> None:
        """Put a :meth:`state_dict` back, the tensors on this buffer's device."""
        for k, v in state.items():
            setattr(self, k, v.to(self.s.device) if isinstance(v, torch.Tensor) else v)
