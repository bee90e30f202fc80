"""Circuit drawings of the model families for the notebooks, drawn by PennyLane from study.pennylane_ref.

The drawing shows the gate structure of one agent's circuit (gate names, no angles), for the first few
layers of a model config. PennyLane is an optional dependency (``pip install "qrl-study[test]"``);
without it :func:`draw_circuit` says so in one line and returns None.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import torch

from . import pennylane_ref
from .circuits import get
from .plots import family_name
from .trainers.barren_plateau import model_config as bp_model_config
from .trainers.supervised import model_config as supervised_model_config


def _small(config: Any, layers: int) -> Any:
    """``config`` with at most ``layers`` layers (drawings of 5 layers at 12 qubits are unreadable)."""
    return dataclasses.replace(config, n_layers=min(config.n_layers, layers))


def draw_circuit(config: Any, layers: int = 2, text: bool = False):
    """A matplotlib Figure (or with ``text``, a string) of the circuit of model ``config``'s family.

    ``config`` is a model config (``run.config.model``); the first ``layers`` layers are drawn."""
    try:
        import pennylane as qml  # optional (the test extra), heavy: loaded only when a drawing is asked for
    except ImportError:
        print('circuit drawings need PennyLane: pip install "qrl-study[test]"')
        return None
    small = _small(config, layers)
    family = get(small.family)(small)
    params = {k: torch.zeros(shape, dtype=torch.float64) for k, shape in family.shapes().items()}
    s = torch.zeros(small.input_dim, dtype=torch.float64)
    circuit = pennylane_ref.qnode(small.family, small.n_qubits, small.n_layers, bool(small.entanglement),
                                  tuple(small.observables), small.encoding)
    if text:
        return qml.draw(circuit, decimals=None)(params, s)
    fig, ax = qml.draw_mpl(circuit, decimals=None, style="pennylane")(params, s)
    shown = f"first {small.n_layers} of {config.n_layers} layers" if small.n_layers < config.n_layers else \
        f"{config.n_layers} layers"
    measured = ", ".join(small.observables)
    ax.set_title(f"{family_name(small.family)}, n = {small.n_qubits}, {shown}; measured: {measured}", fontsize=10)
    return fig


def _run_models(config) -> list:
    """The model configs one run trains: its model, each supervised family at each n, or the barren-plateau
    study's full-encoding UQC at every n."""
    if hasattr(config, "model"):
        return [config.model]
    if hasattr(config, "families"):
        return [supervised_model_config(config, f, n) for f in config.families for n in config.qubits]
    return [bp_model_config(config, n) for n in config.qubits]


def _model_configs(sweep) -> list:
    """One model config per family (and CZ-ring setting) of a sweep, at its smallest n of at least 4 qubits;
    a sweep may mix run kinds (the robustness notebook)."""
    models = [m for r in sweep.runs for m in _run_models(r.config)]
    chosen: dict = {}
    for m in sorted(models, key=lambda m: (m.n_qubits < 4, m.n_qubits)):
        chosen.setdefault((m.family, bool(m.entanglement)), m)
    return list(chosen.values())


def draw_circuits(sweep, layers: int = 2) -> list:
    """A drawing (matplotlib Figure) of each model family in ``sweep``; empty without PennyLane."""
    figures = [draw_circuit(m, layers) for m in _model_configs(sweep)]
    return [f for f in figures if f is not None]
