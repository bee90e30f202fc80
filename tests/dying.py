"""A checkpoint that kills its run: it saves at every tick and raises right after its n-th save, as a worker
killed midway would leave the run (the checkpoint tests import it)."""
from __future__ import annotations

from study.records import checkpoint


class Killed(Exception):
    pass


class DiesAfter(checkpoint.Checkpoint):
    """Saves at every tick and dies right after its n-th save, as a killed worker would."""

    def __init__(self, path, n):
        super().__init__(path, interval_s=0.0)
        self.n = n

    def tick(self, stack):
        super().tick(stack)
        if self.saves == self.n:
            raise Killed
