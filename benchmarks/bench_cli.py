"""Start-up of the command line: wall seconds of ``python -m study --help`` (aim: under 1 s).

``--help`` builds the parser of every command, and each command imports its modules only when it runs
(study.cli), so the answer needs argparse, numpy and three modules of the package. Each sample is a fresh
interpreter (``sys.executable``, so the same environment as the harness); the median of ``REPEATS`` is
reported with the fastest and the slowest, and for comparison the start-up of a bare ``import torch``,
which ``--help`` loaded before the commands were imported lazily.
"""
from __future__ import annotations

import statistics
import subprocess
import sys
import time

REPEATS = 7
AIM_S = 1.0


def wall(args: list[str], repeats: int = REPEATS) -> list[float]:
    """Wall seconds of ``python args`` in ``repeats`` fresh interpreters (output discarded)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, *args], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - t0)
    return times


def run() -> dict:
    rows = []
    for what, args in (("python -m study --help", ["-m", "study", "--help"]),
                       ("python -m study report --help", ["-m", "study", "report", "--help"]),
                       ("python -c 'import torch'", ["-c", "import torch"])):
        t = wall(args)
        rows.append({"command": what, "median_s": round(statistics.median(t), 3), "min_s": round(min(t), 3),
                     "max_s": round(max(t), 3)})
    help_s = rows[0]["median_s"]
    return {"startup": rows, "help_median_s": help_s, "help_under_aim": help_s < AIM_S, "aim_s": AIM_S}
