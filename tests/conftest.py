"""Shared test setup: the tests folder is importable, so every test (and every spawned pool or Dask worker,
which inherits the parent's sys.path) can use the toy run kind in toykind.py. Under pytest-xdist each worker
keeps to its share of the cores."""
from __future__ import annotations

import os
import sys
from pathlib import Path

TESTS = str(Path(__file__).resolve().parent)
if TESTS not in sys.path:
    sys.path.insert(0, TESTS)

if "PYTEST_XDIST_WORKER_COUNT" in os.environ:
    # `make test` runs one worker per core. Torch's default of one thread per core in every worker
    # oversubscribes the machine, and OpenMP's spinning threads then slow each small circuit op several fold.
    # OMP_NUM_THREADS carries the share to the kernels and CLI processes the tests start. The numbers do
    # not depend on the thread count (tests/pipeline/test_layout.py::test_torch_threads_do_not_change_the_bits).
    import torch  # noqa: F401  (imported now, so the count below reaches torch too)

    from study.pipeline.tasks import set_torch_threads

    set_torch_threads(max(1, (os.cpu_count() or 1) // int(os.environ["PYTEST_XDIST_WORKER_COUNT"])))
