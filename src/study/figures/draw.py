"""Circuit drawings of the model families for the notebooks.

The drawing shows the gate structure of one agent's circuit (gate names, no angles), for the first few
layers of a model config. Where PennyLane is installed (the test extra, ``pip install "qrl-study[test]"``),
PennyLane draws the gate-by-gate oracle of study.pennylane_ref, as the committed reports show. Without it,
the package's own drawer draws the family's gate list (:meth:`study.numerics.circuits.base.CircuitFamily.gates`,
what the simulator evolves) with matplotlib: each rotation a box on its wire, each CZ two dots joined by a
line. :func:`drawer` says which of the two draws here, and the notebook says so above the drawings.
"""
from __future__ import annotations

import dataclasses
import importlib.util
from typing import Any

import matplotlib.pyplot as plt
import torch

from ..numerics.circuits import get
from ..numerics.simulator import CZRing, Rotation
from ..trainers.barren_plateau import model_config as bp_model_config
from ..trainers.supervised import model_config as supervised_model_config
from .plots import family_name

PENNYLANE, OWN = "pennylane", "study.figures.draw"  # the two drawers


def drawer() -> str:
    """Which drawer draws the circuits in this process: PENNYLANE where it can be imported, else OWN."""
    try:
        return PENNYLANE if importlib.util.find_spec("pennylane") is not None else OWN
    except ValueError:  # sys.modules["pennylane"] is None: blocked on purpose
        return OWN


def _small(config: Any, layers: int) -> Any:
    """``config`` with at most ``layers`` layers (drawings of 5 layers at 12 qubits are unreadable)."""
    return dataclasses.replace(config, n_layers=min(config.n_layers, layers))


def draw_circuit(config: Any, layers: int = 2, text: bool = False):
    """A matplotlib Figure (or with ``text``, a string) of the circuit of model ``config``'s family.

    ``config`` is a model config (``run.config.model``); the first ``layers`` layers are drawn, by PennyLane
    where it is installed, else by the package's own drawer (:func:`drawer`)."""
    small = _small(config, layers)
    shown = f"first {small.n_layers} of {config.n_layers} layers" if small.n_layers < config.n_layers else \
        f"{config.n_layers} layers"
    title = f"{family_name(small.family)}, n = {small.n_qubits}, {shown}; measured: {', '.join(small.observables)}"
    if drawer() == OWN:
        columns = gate_columns(small)
        return _text(columns, small.n_qubits) if text else _figure(columns, small.n_qubits, title)
    import pennylane as qml  # optional (the test extra), 5 s: only when PennyLane draws

    from .. import pennylane_ref  # imports pennylane: only here

    family = get(small.family)(small)
    params = {k: torch.zeros(shape, dtype=torch.float64) for k, shape in family.shapes().items()}
    s = torch.zeros(small.input_dim, dtype=torch.float64)
    circuit = pennylane_ref.qnode(small.family, small.n_qubits, small.n_layers, bool(small.entanglement),
                                  tuple(small.observables), small.encoding)
    if text:
        return qml.draw(circuit, decimals=None)(params, s)
    fig, ax = qml.draw_mpl(circuit, decimals=None, style="pennylane")(params, s)
    ax.set_title(title, fontsize=10)
    return fig


# the package's own drawer ---------------------------------------------------------------------------

def gate_columns(config: Any) -> list[tuple[str, ...] | tuple[int, int]]:
    """The drawn columns of model ``config``'s circuit, from its family's gate list: a rotation layer is one
    column of gate names, one per wire (``("RY", "RY")``); a CZ ring is one column per CZ, the wire pair
    (``(0, 1)``), in the ring's order (docs/study.md#s1)."""
    family = get(config.family)(config)
    params = {k: torch.zeros((1, *shape), dtype=family.dtype) for k, shape in family.shapes().items()}
    x = torch.zeros((1, 1, config.input_dim), dtype=family.dtype)
    n, columns = config.n_qubits, []
    for layer in family.gates(params, x):
        if isinstance(layer, Rotation):
            columns.append(tuple(f"R{layer.axis.upper()}" for _ in range(n)))
        elif isinstance(layer, CZRing):
            columns += [(q, q + 1) for q in range(n - 1)] + ([(n - 1, 0)] if n > 2 else [])
        else:  # a new layer type: draw it rather than leave it out
            columns.append(tuple(type(layer).__name__ for _ in range(n)))
    return columns


def _text(columns: list, n: int) -> str:
    """One line per wire: ``0: ─RY─RZ─●─...``."""
    rows = [[f"{q}: "] for q in range(n)]
    for col in columns:
        for q in range(n):
            if isinstance(col[0], str):
                rows[q].append(f"─{col[q]}")
            else:
                rows[q].append("─●─" if q in col else ("─│─" if min(col) < q < max(col) else "───"))
    return "\n".join("".join(r) + "─┤" for r in rows)


def _figure(columns: list, n: int, title: str):
    """A matplotlib Figure: wires top to bottom, a box per gate, two dots and a line per CZ."""
    width = len(columns) + 1
    fig, ax = plt.subplots(figsize=(max(4.0, 0.55 * width, 0.08 * len(title)), 0.6 * n + 0.8))  # title fits
    for q in range(n):
        ax.plot([0, width], [-q, -q], color="black", lw=1, zorder=1)
        ax.text(-0.2, -q, str(q), ha="right", va="center", fontsize=9)
    for i, col in enumerate(columns, start=1):
        if isinstance(col[0], str):
            for q, name in enumerate(col):
                ax.add_patch(plt.Rectangle((i - 0.35, -q - 0.3), 0.7, 0.6, facecolor="white", edgecolor="black",
                                           zorder=2))
                ax.text(i, -q, name, ha="center", va="center", fontsize=8, zorder=3)
        else:
            ax.plot([i, i], [-col[0], -col[1]], color="black", lw=1, zorder=2)
            ax.scatter([i, i], [-col[0], -col[1]], color="black", s=25, zorder=3)
    ax.set_xlim(-0.6, width + 0.2)
    ax.set_ylim(-n + 0.4, 0.6)
    ax.axis("off")
    ax.set_title(title, fontsize=10)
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
    """A drawing (matplotlib Figure) of each model family in ``sweep``, by :func:`drawer`."""
    figures = [draw_circuit(m, layers) for m in _model_configs(sweep)]
    return [f for f in figures if f is not None]
