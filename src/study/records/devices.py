"""``device: auto``: each run goes to CUDA only where a short calibration measures it faster.

Small circuits are launch-bound on a GPU (a 4-qubit step is a few hundred tiny kernels), large ones
are matmul-bound, so the choice is per run, not per sweep. ``auto`` is resolved when a sweep is
loaded, before any run is hashed: the stored config names the device that ran it. Without CUDA every
run is on the CPU and nothing is measured. With CUDA, the kind's own ``estimate_seconds`` is timed
on both devices and CUDA wins only by ``MARGIN``; the choice is remembered per machine
(``$XDG_CACHE_HOME/qrl-study/auto-device.json``) so that the terminal, a notebook and a later rerun
resolve a run the same way and find the same stored result.
"""
from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Sequence

from ..base.config import ConfigError
from ..base.fileio import write_json
from .identity import config_hash
from .kinds import kind as run_kind

MARGIN = 1.2  # CUDA must be at least this much faster: near break-even the CPU is the steadier choice


def cache_path() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "qrl-study" / "auto-device.json"


def _machine() -> str:
    """The key of this machine's choices: GPU name and torch version."""
    import torch  # 3.7 s for a bare import of study.records.devices (a sweep loads it through its kind anyway)

    return f"{torch.cuda.get_device_name(0)} torch {torch.__version__}"


def _load() -> dict:
    try:
        return json.loads(cache_path().read_text())
    except (OSError, ValueError):
        return {}


def _save(choices: dict) -> bool:
    """Write the choices; False where the cache cannot be written (they are measured again next time)."""
    try:
        cache_path().parent.mkdir(parents=True, exist_ok=True)
        write_json(cache_path(), choices, indent=1, sort_keys=True)
    except OSError:
        return False
    return True


def choose(kind: str, config: Any, estimate: Callable[[Any], float] | None, choices: dict) -> str:
    """``cuda`` or ``cpu`` for one run: the remembered choice, else the faster by MARGIN of two calibrations."""
    key = config_hash(kind, replace(config, device="cpu"))  # the run itself, whatever device it is given
    if key not in choices:
        if estimate is None:
            choices[key] = "cpu"
        else:
            cpu = float(estimate(replace(config, device="cpu")))
            try:
                cuda = float(estimate(replace(config, device="cuda")))
            except RuntimeError:  # e.g. out of GPU memory for this run: the CPU takes it
                cuda = float("inf")
            choices[key] = "cuda" if cuda * MARGIN < cpu else "cpu"
    return choices[key]


def resolve(runs: Sequence, cuda: bool | None = None) -> tuple[list, str]:
    """Every run (RunSpec, loaded with device cpu) on cpu or cuda as ``auto`` chooses, and a line saying so."""
    import torch  # 3.7 s for a bare import, as above

    cuda = torch.cuda.is_available() if cuda is None else cuda
    if not cuda:
        return list(runs), f"device auto: no CUDA here, {len(runs)} runs on the CPU"
    machines = _load()
    choices = machines.setdefault(_machine(), {})
    out = []
    for spec in runs:
        kind = run_kind(spec.kind)
        estimate = kind.estimate_seconds if kind.estimates else None
        out.append(replace(spec, config=replace(spec.config, device=choose(spec.kind, spec.config, estimate, choices))))
    kept = _save(machines)
    on_cuda = sum(s.config.device == "cuda" for s in out)
    return out, (f"device auto: {on_cuda} runs on CUDA, {len(out) - on_cuda} on the CPU (measured on "
                 f"{_machine()}; CUDA where at least {MARGIN}x faster)"
                 + ("" if kept else f"; not remembered: {cache_path()} cannot be written, so a notebook measures "
                    "again and may choose otherwise near the margin"))


def available_device(name: str):
    """The torch device ``name``; where it is missing (cuda without CUDA) a ConfigError in one line.

    Every run kind calls it before any compute, so ``--device cuda`` on a machine without CUDA stops
    the run up front instead of deep inside torch.
    """
    import torch  # 3.7 s for a bare import of study.records.devices (a kind's module loads it anyway)

    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        why = "this torch has no CUDA" if torch.version.cuda is None else "no CUDA device is visible"
        raise ConfigError(f"device={name!r}: CUDA is not available on this machine ({why}); use --device cpu")
    if device.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"device={name!r}: MPS is not available on this machine; use --device cpu")
    return device
