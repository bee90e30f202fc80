"""Digests: a compact, versioned copy of a finished run, enough to redraw its figures and claims.

A digest is a metrics dict with the same keys as the run's full metrics. Episode data (returns,
lengths, epsilon, solve episode) is kept in full. Every per-training-step series (loss, gradient
norms, ``train_env_step``) becomes its per-agent means over blocks of ``step_stride`` = 20 steps
(float32), plus the per-block means of the per-step mean and variance over agents
(``<key>.agent_mean`` / ``.agent_var``); ``train_steps`` keeps each agent's number of training
steps. Those are exactly what :mod:`study.metrics` computes its per-step curves from, so a digest
and the full metrics give the same figures and verdicts (docs/study.md#s5). Runs without per-step
series (barren plateau, supervised) are small: their digest is their full metrics.

The store writes ``digest.npz`` next to ``metrics.npz``; :mod:`study.report` exports the digests of
a profile's runs into ``reports/<profile>/digests/`` and redraws every notebook from them.
"""
from __future__ import annotations

import dataclasses
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import one_line
from .fileio import atomic_path
from .metrics import RESOLUTION, STEP_INDEX, TRAIN_STEPS, block_mean, over_agents, per_step_keys, training_steps

DIGEST_VERSION = 1  # bump when the layout changes; readers refuse other versions
STEP_STRIDE = RESOLUTION  # the resolution of metrics' per-step statistics: digest and full data agree
DIGEST_FILE, INDEX_FILE = "digest.npz", "index.json"


class DigestError(RuntimeError):
    """A digest is missing, of another format version, or does not match its run."""


class MissingDigests(DigestError):
    """A report was asked for a notebook none of whose runs has a digest yet (not a failure of the code)."""


def make(metrics: Mapping[str, Any], stride: int = STEP_STRIDE) -> dict[str, np.ndarray]:
    """The digest of one run's full metrics."""
    if metrics.get("step_stride", 1) != 1:
        raise DigestError("these metrics are already a digest")
    keys = per_step_keys(metrics) if stride > 1 else []
    out = {k: np.asarray(v) for k, v in metrics.items() if k not in keys}
    if keys:
        out[TRAIN_STEPS] = training_steps(metrics)
        for key in keys:
            x = np.asarray(metrics[key], dtype=float)
            out[key] = block_mean(x, stride).astype(np.float32)
            if key != STEP_INDEX:
                mean, var = (block_mean(v, stride) for v in over_agents(x))
                out[f"{key}.agent_mean"], out[f"{key}.agent_var"] = mean.astype(np.float32), var.astype(np.float32)
    out["step_stride"] = np.array(stride if keys else 1)
    out["digest_version"] = np.array(DIGEST_VERSION)
    return out


def save(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Compressed npz, written atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)


def write(run_dir: str | os.PathLike, metrics: Mapping[str, Any], meta: Mapping | None = None) -> Path:
    """Write the digest of ``metrics`` as <run_dir>/digest.npz (meta.json next to it holds the rest)."""
    path = Path(run_dir) / DIGEST_FILE
    save(path, make(metrics))
    return path


def load(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The arrays of one digest file; refuses another format version, and one that cannot be read names its file."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        raise DigestError(f"{path}: cannot be read ({one_line(e)})") from None
    version = int(arrays.get("digest_version", -1))
    if version != DIGEST_VERSION:
        raise DigestError(f"{path}: digest format version {version}; this package reads version {DIGEST_VERSION}")
    return arrays


def of_result(result) -> dict[str, np.ndarray]:
    """The digest of a stored run: its digest.npz, or made again from metrics.npz when it has none (stored
    before digests) or one of another format version."""
    path = Path(result.path) / DIGEST_FILE
    try:
        return load(path)
    except (FileNotFoundError, DigestError):
        return make(result.metrics)


def match_key(kind: str, config: Any) -> str:
    """The run's store key with the device set to cpu: a digest answers its config on any device."""
    from .store import config_hash, resolve_config

    config = resolve_config(kind, config)
    if dataclasses.is_dataclass(config) and hasattr(config, "device"):
        config = dataclasses.replace(config, device="cpu")
    return config_hash(kind, config)


def is_digest_folder(path: str | os.PathLike) -> bool:
    """True when ``path`` holds exported digests (an index.json written by :func:`export`)."""
    return (Path(path) / INDEX_FILE).is_file()
